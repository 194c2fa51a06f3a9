"""One-step predictor of the nonlinear model in innovations form, for a batch of parameter sets.

For the parameters θ (masses, lengths, inertias, friction of eq 2.6; actuator gain g_a;
actuation delay d = jT + fT, 0 ≤ f < 1) and a gain K (n_x × m)::

    e_k    = y_k − C x̂⁻_k                         (the innovation: what is fitted)
    x̂_k    = x̂⁻_k + K e_k
    x̂⁻_k+1 = RK4 of eq 2.7 from x̂_k over [t_k, t_k + fT) with g_a u_{k−j−1},
             then over [t_k + fT, t_k+1) with g_a u_{k−j}; the known push held as Qe.

This is the predictor of Ljung, *System Identification* (1999) §5.7 for the nonlinear
state-space model, with the gain a free (nuisance) parameter: at the minimum it is the
optimal (Kalman) predictor, so that the innovations are white when the model structure is
right — the unstable pendulum never runs open loop.  S parameter sets run at once, every
state component an array of shape ``(S,)`` (:func:`~invpend_ros.physics.kernel.accelerations_from`
on stacked coefficients), which is how the finite-difference Jacobian costs little more than
one residual.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from invpend_ros.analysis.monte_carlo import stack_coefficients
from invpend_ros.identification.recording import Recording
from invpend_ros.physics.kernel import accelerations_from, Coefficients
from invpend_ros.physics.model import CartPendulum


@dataclass(frozen=True)
class Batch:
    """S parameter sets of the predictor.

    Parameters
    ----------
    models : Sequence[CartPendulum]
        S models of the same number of links.
    gains : numpy.ndarray
        Actuator gains g_a, shape ``(S,)``.
    delays : numpy.ndarray
        Actuation delays d (s), shape ``(S,)``.
    K : numpy.ndarray
        Predictor gains, shape ``(S, n_x, m)``.
    x0 : numpy.ndarray
        Prior states x̂⁻_0, shape ``(S, n_x)``.
    """

    models: Sequence[CartPendulum]
    gains: np.ndarray
    delays: np.ndarray
    K: np.ndarray
    x0: np.ndarray


def _rhs(c: Coefficients, n_q: int, x: np.ndarray, u: np.ndarray, Qe: list | None) -> np.ndarray:
    qdd = accelerations_from(c, list(x[:n_q]), list(x[n_q:]), u, np.sin, np.cos, Qe)
    return np.concatenate([x[n_q:], np.stack(qdd)])


def rk4(c: Coefficients, n_q: int, x: np.ndarray, u: np.ndarray, h: np.ndarray | float,
        Qe: list | None = None) -> np.ndarray:
    """Take one RK4 step of eq 2.7 on a stack of states.

    Parameters
    ----------
    c : Coefficients
        Stacked coefficients of the S models.
    n_q : int
        Number of coordinates N + 1.
    x : numpy.ndarray
        States, shape ``(n_x, S)``.
    u : numpy.ndarray
        Cart force (N), shape ``(S,)``.
    h : numpy.ndarray or float
        Step (s), per model or one for all.
    Qe : list of numpy.ndarray, optional
        Generalised push force per coordinate.

    Returns
    -------
    numpy.ndarray
        The states after the step, shape ``(n_x, S)``.
    """
    k1 = _rhs(c, n_q, x, u, Qe)
    k2 = _rhs(c, n_q, x + (0.5 * h) * k1, u, Qe)
    k3 = _rhs(c, n_q, x + (0.5 * h) * k2, u, Qe)
    k4 = _rhs(c, n_q, x + h * k3, u, Qe)
    return x + (h / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)


def _inputs(rec: Recording, batch: Batch) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per sample and set: force before and after the switch inside the period, and f."""
    T = rec.period
    steps = batch.delays / T
    j = np.floor(steps + 1e-12).astype(int)
    f = np.clip(steps - j, 0.0, 1.0)
    tail = max(0, -int(j.min()))   # a negative delay (a difference step below 0) looks ahead
    padded = np.concatenate([np.zeros(max(int(j.max()), 0) + 1), rec.u, np.full(tail, rec.u[-1])])
    k = np.arange(rec.n)[:, None] + max(int(j.max()), 0) + 1
    after = padded[k - j[None, :]] * batch.gains[None, :]
    before = padded[k - j[None, :] - 1] * batch.gains[None, :]
    return before, after, f


def predict(rec: Recording, state_index: np.ndarray, batch: Batch, weights: np.ndarray,
            keep: bool = False) -> tuple[np.ndarray, np.ndarray | None]:
    """Run the predictor over the recording for every set of the batch.

    Parameters
    ----------
    rec : Recording
        The data.
    state_index : numpy.ndarray
        State index of each measured channel (C is one 1 per row).
    batch : Batch
        The S parameter sets.
    weights : numpy.ndarray
        Residual weight per channel (1/σ), shape ``(m,)``.
    keep : bool, optional
        Also return the prior states x̂⁻_k.

    Returns
    -------
    residuals : numpy.ndarray
        Weighted innovations of the samples that hold a measurement, shape
        ``(S, K_valid · m)`` (channel-major within a sample).
    priors : numpy.ndarray or None
        x̂⁻_k, shape ``(K, S, n_x)``, when ``keep``.
    """
    c = stack_coefficients(batch.models)
    n_q = batch.models[0].n_q
    S, n_x, m = batch.K.shape
    before, after, f = _inputs(rec, batch)
    split = bool(np.any(f > 0.0))
    T = rec.period
    x = batch.x0.T.copy()
    valid = np.all(np.isfinite(rec.y), axis=1)
    out = np.empty((int(valid.sum()), m, S))
    priors = np.empty((rec.n, S, n_x)) if keep else None
    K = np.ascontiguousarray(batch.K.transpose(1, 2, 0))     # (n_x, m, S)
    w = weights[:, None]
    row = 0
    zero = np.zeros(S)
    for k in range(rec.n):
        if keep:
            priors[k] = x.T
        if valid[k]:
            e = rec.y[k][:, None] - x[state_index]
            out[row] = e * w
            row += 1
            x = x + np.einsum("ijs,js->is", K, e)
        Qe = None
        if rec.push[k, 0] or rec.push[k, 1]:
            Qe = [zero + rec.push[k, 0], zero + rec.push[k, 1]] + [zero] * (n_q - 2)
        if split:
            x = rk4(c, n_q, x, before[k], f * T, Qe)
            x = rk4(c, n_q, x, after[k], (1.0 - f) * T, Qe)
        else:
            x = rk4(c, n_q, x, after[k], T, Qe)
    return out.transpose(2, 0, 1).reshape(S, -1), priors


def simulate(model: CartPendulum, gain: float, delay: float, rec: Recording, x0: np.ndarray,
             start: int, steps: int) -> np.ndarray:
    """Simulate the model open loop from x0 at sample ``start`` (the multi-step prediction).

    Parameters
    ----------
    model : CartPendulum
        The model.
    gain, delay : float
        Actuator gain and actuation delay (s).
    rec : Recording
        The recorded forces and pushes.
    x0 : numpy.ndarray
        State at sample ``start``.
    start, steps : int
        First sample and number of periods.

    Returns
    -------
    numpy.ndarray
        States at samples start … start + steps − 1, shape ``(steps, n_x)``.
    """
    batch = Batch([model], np.array([gain]), np.array([delay]), np.zeros((1, model.n_x, 1)),
                  x0[None, :])
    c = stack_coefficients(batch.models)
    before, after, f = _inputs(rec, batch)
    n = min(steps, rec.n - start)
    x = np.asarray(x0, float)[:, None].copy()
    out = np.empty((n, model.n_x))
    zero = np.zeros(1)
    for k in range(start, start + n):
        out[k - start] = x[:, 0]
        Qe = None
        if rec.push[k, 0] or rec.push[k, 1]:
            Qe = [zero + rec.push[k, 0], zero + rec.push[k, 1]] + [zero] * (model.n_q - 2)
        x = rk4(c, model.n_q, x, before[k], f * rec.period, Qe)
        x = rk4(c, model.n_q, x, after[k], (1.0 - f) * rec.period, Qe)
    return out
