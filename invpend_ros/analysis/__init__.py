"""Analyses of a designed loop.

margins, batched simulation, region of attraction, Monte Carlo, run metrics.
"""
