"""Inverted pendulum on a cart balanced by LQR + Kalman filter, as ROS 2 nodes."""

__version__ = "0.1.0"
