"""Parameter values to the designed loop.

the one builder of the controller, the estimator and their margins.
"""
