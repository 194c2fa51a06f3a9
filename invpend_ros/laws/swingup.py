"""Energy-based swing-up with a hand-over to the LQR/LQI balance law.

Åström & Furuta, "Swinging up a pendulum by energy control", Automatica 36 (2000) 287-295,
carried into this package's convention (θ from the upward vertical, positive towards +x).

Energy relative to the pivot.  With the cart acceleration ``a = ẍ`` taken as the input, the
links' equations of motion (rows 1..N of eq 2.6) do not contain ẋ, so the energy of the
links seen from the moving pivot

    E_p = ½ θ̇ᵀ D_θθ(θ) θ̇ + g Σ h_i cos θ_i   (:func:`pivot_energy`, = ``model.energy``
                                                 with ẋ set to 0)

obeys (D_θ0 = [h_i cos θ_i], Ḋ − 2C skew, joint friction F_θθ ⪰ 0)

    dE_p/dt = −a Σ h_i θ̇_i cos θ_i − θ̇ᵀ F_θθ θ̇                        (eq S1)

whereas the total energy of ``model.energy`` changes by the cart power u ẋ − b₀ ẋ², which
says nothing about the links.  E_p = g Σ h_i = ``model.upright_energy()`` at the upright
rest state.  Choosing (eq S2, the Åström-Furuta law in this convention)

    a = sat_{a_max}( k (E_p − E_up) sign(Σ h_i θ̇_i cos θ_i) ) − k_x (x − x_sp) − k_v ẋ

gives, with the centring terms small, dE_p/dt = −min(k |E_p − E_up|, a_max) ·
sign(E_p − E_up) · |Σ h_i θ̇_i cos θ_i| − friction: E_p is driven monotonically towards
E_up, and for one link the orbit E_p = E_up ends at the upright.  The centring terms
(k_x, k_v) keep the cart near the setpoint.  The force realising ``a`` exactly is the
collocated partial feedback linearisation ``u = (a − α(x)) / β(x)`` with
ẍ = α(x) + β(x) u from eq 2.7 (:func:`force_for_acceleration`), then clipped to
±force_limit.

Hand-over.  The balance law (:class:`~invpend_ros.laws.feedback.Controller` on the state with θ
wrapped to (−π, π], integrator cleared at the switch) takes over inside the catch set

    |θ_i| < θ_c  and  |θ̇_i + λ θ_i| < ω_c   for every link                   (eq S3)

and hands back only outside ``release_factor`` times that set (hysteresis).  λ = ω₀ =
√(g h₁/D₁₁) aligns the set with the direction θ̇ = −ω₀ θ along which the pumped pendulum
arrives (the homoclinic orbit near the top); the balance loop's region of attraction under
a force limit is a narrow band along that same direction, so an axis-aligned box
(λ = 0) fitting inside it is several times smaller.
:func:`invpend_ros.analysis.attraction.catch_box` picks the largest-area θ_c, ω_c free of
unstabilised points of a region-of-attraction grid of the balance loop under the same force limit
(:mod:`invpend_ros.analysis.attraction`), shrunk by a margin.

More links.  Everything above is written for N links (E_p, eq S1 and S2 hold as they
stand), but for the double pendulum it is a partial result: E_p reaches about E_up within
seconds and stays near it, yet the motion on that energy surface is not the single
link's homoclinic orbit, so the state only rarely passes through a catch set of the DPIC
LQR (1 of 20 sixty-second runs was caught, see ``test/laws/test_swingup.py``).  There is no
automatic catch set for N > 1: give ``catch_angle`` and ``catch_rate``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from invpend_ros.physics.angles import wrap_angle
from invpend_ros.params.checks import ConfigError, non_negative, positive
from invpend_ros.design.lqr import Design
from invpend_ros.laws.feedback import Controller
from invpend_ros.physics.model import CartPendulum
from invpend_ros.params.schema import default


def upright_rate(model: CartPendulum) -> float:
    """Return ω₀ = √(g h₁ / D₁₁), the free bottom link's divergence rate at the upright.

    Near the top the homoclinic orbit E_p = E_up of a single link is θ̇ = −ω₀ θ, the
    direction along which a pumped pendulum arrives, and along which the region of
    attraction of the balance loop is elongated (eq S3 uses it as the catch-box slope).

    Parameters
    ----------
    model : CartPendulum
        The model; D and h of eq 2.6.

    Returns
    -------
    float
        ω₀ in 1/s.
    """
    D = model.mass_matrix(np.zeros(model.n_q))
    return math.sqrt(model.gravity * D[0, 1] / D[1, 1])


def pivot_energy(model: CartPendulum, x: np.ndarray) -> np.ndarray:
    """Return E_p of the module docstring: the links' energy seen from the pivot.

    Parameters
    ----------
    model : CartPendulum
        The model (eq 2.6).
    x : ndarray
        State ``[q, q̇]``, shape ``(..., n_x)``.

    Returns
    -------
    ndarray
        E_p in J, shape ``(...)``.
    """
    y = np.array(x, dtype=float)
    y[..., model.n_q] = 0.0
    return model.energy(y)


def pumping_direction(model: CartPendulum, x: np.ndarray) -> np.ndarray:
    """Return θ̇ᵀ D_θ0(θ) = Σ h_i θ̇_i cos θ_i, so that dE_p/dt = −ẍ · this − friction (eq S1).

    Parameters
    ----------
    model : CartPendulum
        The model (eq 2.6).
    x : ndarray
        State ``[q, q̇]``, shape ``(..., n_x)``.

    Returns
    -------
    ndarray
        Σ h_i θ̇_i cos θ_i in kg·m/s, shape ``(...)``.
    """
    x = np.asarray(x, dtype=float)
    n = model.n_q
    coupling = model.mass_matrix(x[..., :n])[..., 0, 1:]   # D_0i = h_i cos θ_i
    return np.sum(coupling * x[..., n + 1:], axis=-1)


def force_for_acceleration(model: CartPendulum, x: np.ndarray, accel: float) -> float:
    """Return the force u giving ẍ = accel: ẍ = α(x) + β(x) u is affine in u (eq 2.7), β > 0.

    Parameters
    ----------
    model : CartPendulum
        The model (eq 2.6).
    x : ndarray
        State ``[q, q̇]``, shape ``(n_x,)``.
    accel : float
        Wanted cart acceleration in m/s².

    Returns
    -------
    float
        u in N.
    """
    q, qd = x[:model.n_q], x[model.n_q:]
    alpha = float(model.accelerations(q, qd, 0.0)[0])
    beta = float(model.accelerations(q, qd, 1.0)[0]) - alpha
    return (accel - alpha) / beta


@dataclass(frozen=True)
class SwingUpSettings:
    """Gains of eq S2 and the catch set of eq S3.

    energy_gain k in (m/s²)/J, accel_limit a_max in m/s², centring_gain k_x in 1/s²,
    centring_damping k_v in 1/s; catch_angle θ_c (rad), catch_rate ω_c (rad/s) and
    catch_slope λ (1/s) of eq S3 — θ_c = ω_c = 0 picks them from the balance loop's region
    of attraction (:func:`invpend_ros.analysis.attraction.auto_catch_box`), a negative slope means
    λ = ω₀ (:func:`upright_rate`); release_factor (≥ 1) scales the catch set to the set outside
    which balance hands back to swing-up; track_limit (m, 0: none) enters that region of attraction
    as a failure bound.

    Parameters
    ----------
    energy_gain, accel_limit, centring_gain, centring_damping : float
        k, a_max, k_x, k_v of eq S2.
    catch_angle, catch_rate, catch_slope : float
        θ_c, ω_c, λ of eq S3.
    release_factor : float
        Scale of the catch set outside which balance hands back.
    track_limit : float
        Failure bound on |x_cart| in m for the automatic catch set.
    """

    energy_gain: float = default("swingup_energy_gain")
    accel_limit: float = default("swingup_accel_limit")
    centring_gain: float = default("swingup_centring_gain")
    centring_damping: float = default("swingup_centring_damping")
    catch_angle: float = default("swingup_catch_angle")
    catch_rate: float = default("swingup_catch_rate")
    catch_slope: float = default("swingup_catch_slope")
    release_factor: float = default("swingup_release_factor")
    track_limit: float = default("swingup_track_limit")

    def __post_init__(self) -> None:
        """Validate (ConfigError names the ``swingup_*`` parameter)."""
        for name in ("energy_gain", "accel_limit"):
            positive(f"swingup_{name}", getattr(self, name))
        for name in ("centring_gain", "centring_damping", "catch_angle", "catch_rate",
                     "track_limit"):
            non_negative(f"swingup_{name}", getattr(self, name))
        if (self.catch_angle == 0.0) != (self.catch_rate == 0.0):
            raise ConfigError("swingup_catch_angle: set both it and swingup_catch_rate, or "
                              "neither (0: from the region of attraction)")
        if not self.release_factor >= 1.0:
            raise ConfigError(f"swingup_release_factor: must be >= 1, got "
                              f"{self.release_factor:g}")

    @property
    def auto_catch(self) -> bool:
        """Whether θ_c, ω_c come from the region of attraction."""
        return self.catch_angle == 0.0


def swingup_from_params(params: Mapping[str, Any]) -> SwingUpSettings:
    """Build the settings from ``swingup_energy_gain``, ``swingup_catch_angle``, … .

    Parameters
    ----------
    params : mapping
        Node parameters; missing ``swingup_*`` keys take the defaults.

    Returns
    -------
    SwingUpSettings
        The validated settings.
    """
    values = {name: float(params.get(f"swingup_{name}", default(f"swingup_{name}")))
              for name in SwingUpSettings.__dataclass_fields__}
    return SwingUpSettings(**values)


def swingup_acceleration(model: CartPendulum, x: np.ndarray, settings: SwingUpSettings,
                         setpoint: float = 0.0) -> float:
    """Return the cart acceleration of eq S2, clipped to ±accel_limit.

    Parameters
    ----------
    model : CartPendulum
        The model (eq 2.6).
    x : ndarray
        State ``[q, q̇]``, shape ``(n_x,)``.
    settings : SwingUpSettings
        Gains of eq S2.
    setpoint : float
        Cart position the centring term pulls to, in m.

    Returns
    -------
    float
        ẍ in m/s².
    """
    s = settings
    direction = 1.0 if pumping_direction(model, x) >= 0.0 else -1.0  # sign, with sign(0) = 1
    error = float(pivot_energy(model, x)) - model.upright_energy()
    pump = min(max(s.energy_gain * error * direction, -s.accel_limit), s.accel_limit)
    a = pump - s.centring_gain * (x[0] - setpoint) - s.centring_damping * x[model.n_q]
    return min(max(a, -s.accel_limit), s.accel_limit)


class SwingUpController:
    """Energy swing-up, then LQR/LQI balance: the interface of :class:`Controller`.

    ``step(x_hat) -> u``, ``reset()``, ``retune(design, setpoint, force_limit)``,
    ``saturated``, ``design``, ``setpoint``, ``force_limit``, ``z``, ``w``, plus ``mode``
    (``"swingup"`` or ``"balance"``) and ``switches`` (number of mode changes).

    Parameters
    ----------
    model : CartPendulum
        Model of eqs S1-S2.
    design : Design
        Balance design.
    setpoint : float
        Cart setpoint in m.
    force_limit : float
        Saturation of |u| in N; 0 for none.
    settings : SwingUpSettings, optional
        Swing-up gains and catch set; the defaults if None.
    """

    def __init__(self, model: CartPendulum, design: Design, setpoint: float = 0.0,
                 force_limit: float = 0.0, settings: SwingUpSettings | None = None) -> None:
        """Start in swing-up mode with a cleared balance integrator."""
        self.model = model
        self.settings = settings or SwingUpSettings()
        self.balance = Controller(design, setpoint, force_limit)
        s = self.settings
        self._use(s)
        self.mode = "swingup"
        self.switches = 0
        self._swing_saturated = False

    # ---------------------------------------------------- Controller interface
    design = property(lambda self: self.balance.design, doc="Balance design (K, k_z, …).")
    setpoint = property(lambda self: self.balance.setpoint, doc="Cart setpoint in m.")
    force_limit = property(lambda self: self.balance.force_limit, doc="Force limit in N.")
    z = property(lambda self: self.balance.z, doc="LQI integrator state.")
    w = property(lambda self: self.balance.w, doc="Seed-form integrator state.")

    @property
    def saturated(self) -> bool:
        """Whether the last force was clipped to the limit."""
        return self.balance.saturated if self.mode == "balance" else self._swing_saturated

    def retune(self, design: Design, setpoint: float, force_limit: float,
               settings: SwingUpSettings | None = None) -> None:
        """Swap in a new balance design, limits and settings if given; keep mode and integrator.

        The catch set must be explicit (the builder resolves an automatic one with
        :func:`invpend_ros.analysis.attraction.resolve_catch`, once per design); the balance
        law is retuned by :meth:`Controller.retune`.

        Parameters
        ----------
        design : Design
            New balance design.
        setpoint : float
            Cart setpoint in m.
        force_limit : float
            Saturation of |u| in N; 0 for none.
        settings : SwingUpSettings, optional
            New gains of eq S2 and catch set of eq S3; None keeps the current ones.
        """
        if settings is not None and settings != self.settings:
            self._use(settings)
            self.settings = settings
        self.balance.retune(design, setpoint, force_limit)

    def _use(self, s: SwingUpSettings) -> None:
        if s.auto_catch:
            raise ValueError("swingup: the catch set must be explicit; resolve the automatic "
                             "one first (invpend_ros.analysis.attraction.resolve_catch)")
        self.slope = upright_rate(self.model) if s.catch_slope < 0 else s.catch_slope
        self.catch = (s.catch_angle, s.catch_rate)

    def reset(self) -> None:
        """Back to swing-up with a cleared integrator."""
        self.balance.reset()
        self.mode = "swingup"
        self._swing_saturated = False

    # ------------------------------------------------------------------ step
    def in_box(self, x_hat: np.ndarray, scale: float = 1.0) -> bool:
        """Whether x̂ is in the catch set of eq S3 scaled by ``scale``, for every link.

        Parameters
        ----------
        x_hat : numpy.ndarray
            State estimate ``[q, q̇]``, shape ``(n_x,)``; θ is wrapped to (−π, π] first.
        scale : float, optional
            Factor on θ_c and ω_c (``release_factor`` for the hand-back test).

        Returns
        -------
        bool
            |θ_i| < scale·θ_c and |θ̇_i + λ θ_i| < scale·ω_c for every link i.
        """
        n = self.model.n_q
        theta = wrap_angle(x_hat[1:n])
        nu = x_hat[n + 1:] + self.slope * theta
        return bool(np.all(np.abs(theta) < scale * self.catch[0])
                    and np.all(np.abs(nu) < scale * self.catch[1]))

    def step(self, x_hat: np.ndarray) -> float:
        """Force for this period: switch mode with hysteresis, then apply that mode's law.

        Balance: :meth:`Controller.step` on x̂ with θ wrapped; swing-up: the force of
        :func:`force_for_acceleration` for eq S2's acceleration, clipped to ±force_limit.

        Parameters
        ----------
        x_hat : numpy.ndarray
            State estimate ``[q, q̇]``, shape ``(n_x,)``.

        Returns
        -------
        float
            Force u in N, within ±force_limit.
        """
        x_hat = np.asarray(x_hat, dtype=float)
        if self.mode == "swingup" and self.in_box(x_hat):
            self.mode = "balance"
            self.balance.reset()
            self.switches += 1
        elif self.mode == "balance" and not self.in_box(x_hat, self.settings.release_factor):
            self.mode = "swingup"
            self.switches += 1
        if self.mode == "balance":
            x = x_hat.copy()
            x[1:self.model.n_q] = wrap_angle(x[1:self.model.n_q])
            return self.balance.step(x)
        a = swingup_acceleration(self.model, x_hat, self.settings, self.setpoint)
        u = force_for_acceleration(self.model, x_hat, a)
        u_sat = self.balance.saturate(u)
        self._swing_saturated = u_sat != u
        return u_sat
