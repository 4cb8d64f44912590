"""Decentralised planning of a scenario's robots: the methods and their settings
(`methods`), and the planner that checks, samples, guides, re-times and retries them
(`planner`)."""
