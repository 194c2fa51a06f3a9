"""System identification of the cart-pendulum from a recording (prediction-error method).

recording (messages → arrays), parameters (θ ↔ model), predictor (innovations of the
nonlinear model), fit (least squares, covariance), identifiability, whiteness, report.
"""
