"""The simulated plant.

noisy RK4 steps, actuation and its delay, the loop clock, truth vs belief.
"""
