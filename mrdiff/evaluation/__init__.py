"""Measuring plans: metrics, validity, the strict criterion, statistics, the oracle, tables."""
