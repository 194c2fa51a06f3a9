"""What the plant node publishes and hears besides the loop.

outputs, pushes, counters, viewer topics.
"""
