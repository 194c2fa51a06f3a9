"""ROS-free closed loops for the batch and region-of-attraction tests (analysis.batch)."""

import numpy as np

from invpend_ros.analysis.batch import ClosedLoop
from invpend_ros.design.lqr import design_controller
from invpend_ros.params.settings import controller_from_params

#: Control period of these loops (s).
T = 0.01


def loop_for(model, force_limit=0.0, integral="none", estimator=None):
    """Return the model's LQR loop at :data:`T` (integral ``none`` unless given)."""
    d = design_controller(model, controller_from_params(model, {"integral": integral}), T)
    return ClosedLoop(model, d, force_limit=force_limit, estimator=estimator)


def pic_states(thetas):
    """Return single-pendulum initial states at rest with the pole angles ``thetas``."""
    x0 = np.zeros((len(thetas), 4))
    x0[:, 1] = thetas
    return x0
