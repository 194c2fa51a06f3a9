"""A known, bounded test signal added to the commanded force, so that a closed loop is informative.

The value is a pure function of the sample stamp (and the seed), so a lockstep run stays
bit-identical for a seed and a restart does not change the signal:

* ``prbs`` — a random binary sequence ±a, one fair coin per block of
  ``hold = max(1, round(1/(2 f_hi T)))`` periods (its spectrum is flat up to about f_hi; the
  lower band edge is not used), the coin of block b the top bit of splitmix64(seed, b);
* ``chirp`` — a sine of amplitude a whose frequency sweeps linearly from f_lo to f_hi over
  :data:`CHIRP_SWEEP` seconds, repeated;
* ``none`` — zero.

The controller node adds it after the law (after the law's saturation), clips the sum to
±force_limit again, and publishes the sum on ``force``: the recorded force is what was
commanded, excitation included (docs/identification.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

from invpend_ros.params.checks import ConfigError
from invpend_ros.params.schema import default

KINDS = ("none", "prbs", "chirp")
#: Seconds of one chirp sweep from f_lo to f_hi.
CHIRP_SWEEP = 10.0
_MASK = (1 << 64) - 1


def _splitmix64(z: int) -> int:
    z = (z + 0x9E3779B97F4A7C15) & _MASK
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _MASK
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _MASK
    return z ^ (z >> 31)


@dataclass(frozen=True)
class Excitation:
    """The test signal of one configuration.

    Parameters
    ----------
    kind : str
        ``none``, ``prbs`` or ``chirp``.
    amplitude : float
        Amplitude a in N (≥ 0).
    band : tuple of float
        (f_lo, f_hi) in Hz, 0 ≤ f_lo ≤ f_hi.
    seed : int
        Seed of the PRBS.
    period : float
        Control period T in s.
    """

    kind: str = default("excitation")
    amplitude: float = default("excitation_amplitude")
    band: tuple[float, float] = default("excitation_band")
    seed: int = default("excitation_seed")
    period: float = 0.01

    def __post_init__(self) -> None:
        """Check the values (a one-line ConfigError naming the parameter)."""
        if self.kind not in KINDS:
            raise ConfigError(f"excitation: must be one of {', '.join(KINDS)}; got {self.kind!r}")
        if not (math.isfinite(self.amplitude) and self.amplitude >= 0.0):
            raise ConfigError(
                f"excitation_amplitude: must be finite and >= 0, got {self.amplitude}")
        lo, hi = (float(b) for b in self.band)
        if not (0.0 <= lo <= hi and math.isfinite(hi)) or (self.kind != "none" and hi <= 0):
            raise ConfigError(f"excitation_band: expected [f_lo, f_hi] with 0 <= f_lo <= f_hi, "
                              f"f_hi > 0; got {list(self.band)}")

    @property
    def hold(self) -> int:
        """Return the PRBS block length in periods."""
        return max(1, int(round(1.0 / (2.0 * self.band[1] * self.period))))

    def value(self, stamp_ns: int) -> float:
        """Return the test signal at the sample stamped ``stamp_ns``.

        Parameters
        ----------
        stamp_ns : int
            Sample stamp t_k in ns.

        Returns
        -------
        float
            The signal in N (0 for ``none``).
        """
        if self.kind == "none" or self.amplitude == 0.0:
            return 0.0
        k = int(round(stamp_ns * 1e-9 / self.period))
        if self.kind == "prbs":
            z = _splitmix64((self.seed & _MASK) * 0x100000001B3 ^ (k // self.hold))
            return self.amplitude if z >> 63 else -self.amplitude
        lo, hi = self.band
        t = (k * self.period) % CHIRP_SWEEP
        phase = 2.0 * math.pi * (lo * t + 0.5 * (hi - lo) / CHIRP_SWEEP * t * t)
        return self.amplitude * math.sin(phase)

    def add(self, u: float, stamp_ns: int, force_limit: float) -> tuple[float, float]:
        """Return (u + signal clipped to ±force_limit, the signal).

        Parameters
        ----------
        u : float
            The law's force in N.
        stamp_ns : int
            Sample stamp in ns.
        force_limit : float
            Limit on |u| in N (0: none).

        Returns
        -------
        total : float
            The force to command, N.
        signal : float
            The test signal, N.
        """
        s = self.value(stamp_ns)
        total = u + s
        if force_limit > 0.0 and abs(total) > force_limit:
            total = math.copysign(force_limit, total)
        return total, s


def from_params(values: Mapping[str, Any], period: float) -> Excitation:
    """Build the excitation of the controller's ``excitation*`` parameters.

    Parameters
    ----------
    values : Mapping[str, Any]
        Parameter values (missing names take the schema default).
    period : float
        Control period T in s.

    Returns
    -------
    Excitation
        The validated signal (ConfigError naming a bad parameter).
    """
    band = values.get("excitation_band")
    band = default("excitation_band") if band is None or len(band) == 0 else band
    if len(band) != 2:
        raise ConfigError(f"excitation_band: expected [f_lo, f_hi], got {list(band)}")
    return Excitation(str(values.get("excitation", default("excitation"))),
                      float(values.get("excitation_amplitude", default("excitation_amplitude"))),
                      (float(band[0]), float(band[1])),
                      int(values.get("excitation_seed", default("excitation_seed"))), period)
