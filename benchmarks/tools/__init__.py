"""Checks a user runs on their own maze or scenario, in seconds, with no trained model."""
