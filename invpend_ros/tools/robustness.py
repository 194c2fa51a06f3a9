r"""Robustness of a configured loop: margins, sensitivity peaks and the fundamental limit.

::

    ros2 run invpend_ros robustness --params-file config/single.yaml \
        [--time-mode lockstep] [--json] [--out DIR]

Reads the params file as the nodes would (``/**`` merged with the estimator's and the
controller's sections), designs the loop with the core (the delay the loop has from
``actuation_delay``, ``time_mode`` and ``actuation``,
:func:`invpend_ros.design.delay.design_delay`), and prints the margins of
:func:`invpend_ros.analysis.margins.analyse` with the loop broken at the plant input, then the
fundamental |S| bound of the standard sensor sets.  ``--json`` prints one JSON object instead;
``--out DIR`` writes ``nyquist.png`` and ``sensitivity.png``. A ``filter: ekf`` estimator is
analysed as its upright linearisation (the KF), a ``mode: swingup`` controller by its balance law.
No rclpy.
"""

from __future__ import annotations

import os

from invpend_ros.blas import single_thread_blas

single_thread_blas(os.environ)    # before numpy loads: the matrices are below 40 × 40

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from typing import Any, Mapping, NoReturn, Sequence  # noqa: E402

from invpend_ros.analysis.margins import (analyse, fundamental_bound, loop_response,  # noqa: E402
                                          Robustness)
from invpend_ros.analysis.sampled_loop import SampledLoop  # noqa: E402
from invpend_ros.assembly.designed_loop import configured_loop  # noqa: E402
from invpend_ros.interface import TIME_MODES  # noqa: E402
from invpend_ros.params import files  # noqa: E402
from invpend_ros.params.checks import ConfigError  # noqa: E402
from invpend_ros.params.schema import with_defaults  # noqa: E402
from invpend_ros.params.settings import measurement_matrix  # noqa: E402
from invpend_ros.physics.model import CartPendulum  # noqa: E402


class UsageError(Exception):
    """A user mistake: reported as one line, exit code 2."""


@dataclass(frozen=True)
class Configured:
    """The analysed loop of a params file and what it was built from."""

    model_name: str
    model: CartPendulum
    channels: tuple[str, ...]
    time_mode: str
    loop: SampledLoop
    truth_differs: tuple[str, ...] = ()
    law: str = "balance"       # the key of assembly.designed_loop.LAWS


def configured(path: str, time_mode: str | None = None) -> Configured:
    """Build the loop of a params file (:func:`configured_loop` of the assembly).

    A ConfigError for an invalid configuration, a UsageError for an unreadable file.
    """
    try:
        p = files.loop_params(path, time_mode)
    except files.ParamFileError as exc:
        raise UsageError(f"--params-file: cannot read {' '.join(str(exc).split())}") from None
    c = configured_loop(p["controller"], p["estimator"], p["plant"])
    return Configured(with_defaults("controller", p["controller"])["model"], c.controller.model,
                      c.estimator.settings.channels, c.controller.timing.time_mode, c.loop,
                      c.truth_differs, c.controller.law)


def standard_sensor_sets(model: CartPendulum) -> list[list[str]]:
    """Cart only; cart and every angle; the full state."""
    angles = [f"pole{i}_angle" for i in range(1, model.n_links + 1)]
    rates = ["cart_velocity"] + [f"pole{i}_velocity" for i in range(1, model.n_links + 1)]
    return [["cart_position"], ["cart_position", *angles], ["cart_position", *angles, *rates]]


def report(c: Configured, r: Robustness) -> dict[str, Any]:
    """Return the JSON object: the keys of issue 10 §4, nothing else."""
    n_links = c.loop.model.n_links
    sets = [{"measured": s, "fundamental_sensitivity_bound":
             fundamental_bound(c.loop.A, c.loop.B, measurement_matrix(s, n_links))}
            for s in standard_sensor_sets(c.loop.model)]
    return {"model": c.model_name, "measured": list(c.channels), "time_mode": c.time_mode,
            "design_delay_s": c.loop.design_delay, "spectral_radius": r.spectral_radius,
            "gain_margin": list(r.gain_margin), "phase_margin_deg": r.phase_margin_deg,
            "delay_margin_s": r.delay_margin_s, "sensitivity_peak": r.sensitivity_peak,
            "complementary_sensitivity_peak": r.complementary_sensitivity_peak,
            "fundamental_sensitivity_bound": r.fundamental_sensitivity_bound,
            "sensor_sets": sets}


# ------------------------------------------------------------------ output
def _num(v: float | None, fmt: str = ".4g") -> str:
    return "inf" if v is None else format(v, fmt)


def table(rep: Mapping[str, Any]) -> str:
    """Human-readable report."""
    lo, hi = rep["gain_margin"]
    dm = rep["delay_margin_s"]
    rho = rep["spectral_radius"]
    lines = [
        f"model {rep['model']}, measured {', '.join(rep['measured'])}, "
        f"time_mode {rep['time_mode']}, design delay {rep['design_delay_s'] * 1e3:.4g} ms",
        f"  closed-loop spectral radius   {rho:.6f}" + ("" if rho < 1 else "  UNSTABLE"),
        f"  gain margin (actuator gain)   {_num(lo)} .. {_num(hi)}",
        f"  phase margin                  {rep['phase_margin_deg']:.3g} deg",
        "  delay margin                  "
        + ("inf" if dm is None else f"{dm * 1e3:.4g} ms of extra delay"),
        f"  Ms = max|S|                   {rep['sensitivity_peak']:.4g}",
        f"  Mt = max|T|                   {rep['complementary_sensitivity_peak']:.4g}",
        f"  fundamental bound on Ms       {rep['fundamental_sensitivity_bound']:.4g}",
        "sensor set -> fundamental bound on Ms (any controller)"]
    for s in rep["sensor_sets"]:
        lines.append(f"  {s['fundamental_sensitivity_bound']:8.4g}  {', '.join(s['measured'])}")
    return "\n".join(lines)


def plots(loop: SampledLoop, out: str) -> list[str]:
    """Write nyquist.png and sensitivity.png into ``out``; return their paths."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from invpend_ros.analysis.margins import frequency_grid

    os.makedirs(out, exist_ok=True)
    w = frequency_grid(loop.period)
    Lw = loop_response(loop, w)
    S = 1.0 / (1.0 + Lw)
    fig, ax = plt.subplots(figsize=(6, 6))
    for sign, style in ((1, "-"), (-1, "--")):
        ax.plot(Lw.real, sign * Lw.imag, style, color="C0", lw=1)
    ax.plot([-1], [0], "r+", ms=12, mew=2, label="−1")
    ax.add_patch(plt.Circle((0, 0), 1, fill=False, ls=":", color="grey"))
    r = max(3.0, 2.0 * float(np.abs(1.0 + Lw).min()) + 2.0)
    ax.set(xlim=(-r, r), ylim=(-r, r), aspect="equal", xlabel="Re L", ylabel="Im L",
           title="Nyquist of L(z) = −K(z)P(z), broken at the plant input")
    ax.legend()
    paths = [os.path.join(out, "nyquist.png"), os.path.join(out, "sensitivity.png")]
    fig.savefig(paths[0], dpi=110)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.loglog(w, np.abs(S), label="|S|")
    ax.loglog(w, np.abs(Lw * S), label="|T|")
    ax.axvline(math.pi / loop.period, color="grey", ls=":", label="Nyquist π/T")
    ax.set(xlabel="ω [rad/s]", ylabel="magnitude", title="Sensitivity at the plant input")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.savefig(paths[1], dpi=110)
    plt.close(fig)
    return paths


# ------------------------------------------------------------------ main
class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        raise UsageError(message)


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    """Command line of the module docstring."""
    p = _Parser(prog="robustness", description=__doc__.split("\n\n")[0])
    p.add_argument("--params-file", required=True, help="ROS 2 params YAML (config/*.yaml)")
    p.add_argument("--time-mode", choices=TIME_MODES, help="override time_mode of the file")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--out", help="directory for nyquist.png and sensitivity.png")
    return p.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point ``robustness``; exit 2 with one line on a user mistake."""
    try:
        args = parse_args(argv)
        c = configured(args.params_file, args.time_mode)
    except (UsageError, ConfigError) as exc:
        print(f"robustness: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    rep = report(c, analyse(c.loop))
    print(json.dumps(rep) if args.json else table(rep))
    if c.truth_differs and not args.json:
        print(f"the plant differs from what the estimator and controller believe: "
              f"{', '.join(c.truth_differs)} (plant delay {c.loop.plant_delay * 1e3:.4g} ms); "
              f"the margins are those of the true loop")
    if c.law == "mpc" and not args.json:
        print("law mpc: these are the margins of its unconstrained law, the LQR/LQI of the same "
              "design (the MPC equals it wherever no force or track bound binds); where a bound "
              "binds the loop is not linear and has no such margins")
    if args.out:
        for path in plots(c.loop, args.out):
            print(f"wrote {path}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
