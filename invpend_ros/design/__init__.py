"""Designs from settings.

LQR/LQI gains, the delay rule and augmentation, the Kalman filter's noise and gains.
"""
