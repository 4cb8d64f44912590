"""What a method, a model or a setting does to the results: plan quality, wall safety,
interference, the guide's anatomy, variants side by side."""
