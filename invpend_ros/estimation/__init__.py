"""State estimators stepped per measurement: the Kalman filter and the EKF (filterpy)."""
