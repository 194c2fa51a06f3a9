r"""Region-of-attraction sweep of the balancing loop: JSON summary and a heat-map PNG.

::

    python -m invpend_ros.tools.roa --model single --grid 101 --horizon 5 --force-limit 20 \
        [--params-file config/single.yaml] [--estimator [--noise-seed 1]] \
        [--law lqr|mpc|both] --out roa.png

Without ``--params-file`` the core defaults are used (:func:`config.model_from_params` etc.
on an empty mapping).  With one, the ``controller`` (and for ``--estimator`` the
``estimator``) of the root namespace gets its parameters as ROS 2 gives them
(:mod:`invpend_ros.params.files`: ``/**``, ``/**/controller``, ``/controller``); the plant's
supply ``physics_rate`` (RK4 substeps), ``track_limit`` and ``fall_angle``.  Command-line
values override the file.  ``--law mpc`` closes the loop with the constrained MPC the controller
node builds (its ``mpc_*`` rows, the same force limit, the track limit as its constraint),
one QP per sample and step (per-sample laws of :class:`~invpend_ros.analysis.batch.
ClosedLoop`: slow); ``--law both`` sweeps the saturated LQR and the MPC under the same
limits, draws them side by side and reports ``area_mpc_over_lqr`` (the ratio of their
stabilised fractions of the grid).  No rclpy.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from functools import partial
from typing import Any, Mapping, TextIO

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.colors import ListedColormap  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402

from invpend_ros.assembly.designed_loop import build_controller, make_controller  # noqa: E402
from invpend_ros.params import files as paramfile  # noqa: E402
from invpend_ros.params.checks import ConfigError  # noqa: E402
from invpend_ros.params.schema import default  # noqa: E402
from invpend_ros.params.settings import (controller_from_params,  # noqa: E402
                                         estimator_from_params, timing_from_params)
from invpend_ros.params.settings import model_from_params  # noqa: E402
from invpend_ros.design.lqr import design_controller  # noqa: E402
from invpend_ros.analysis.attraction import (default_ranges, region_of_attraction,  # noqa: E402
                                             RoaGrid, sweep_plane)
from invpend_ros.analysis.batch import BatchKalman, ClosedLoop, Criteria  # noqa: E402

_LABELS = {"theta1": "θ1 [rad]", "theta2": "θ2 [rad]", "theta1_dot": "θ̇1 [rad/s]"}


def build_loop(args: argparse.Namespace) -> tuple[ClosedLoop, Criteria, dict[str, Any]]:
    """Model, design, optional estimator and criteria from the file and the command line."""
    docs = [paramfile.load(args.params_file)] if args.params_file else []
    ctl = paramfile.node_params(docs, "controller")
    plant = paramfile.node_params(docs, "plant")
    if args.model:
        ctl["model"] = plant["model"] = args.model
    if args.force_limit is not None:
        ctl["force_limit"] = args.force_limit
    model = model_from_params(ctl)
    settings = controller_from_params(model, ctl)
    timing = timing_from_params(plant)
    design = design_controller(model, settings, timing.period)
    estimator, channels = None, None
    if args.estimator:
        est_settings = estimator_from_params(model, paramfile.node_params(docs, "estimator"))
        estimator = BatchKalman(model, est_settings, timing.period, args.noise_seed)
        channels = list(est_settings.channels)
    track = args.track_limit if args.track_limit is not None else \
        float(plant.get("track_limit") or default("track_limit"))
    fall = args.fall_angle if args.fall_angle is not None else \
        float(plant.get("fall_angle") or default("fall_angle")) or 0.5 * math.pi
    law = None
    if args.law == "mpc":     # the node's own builder: the same design and limits
        mpc = build_controller({**ctl, "law": "mpc", "time_mode": "lockstep",
                                "track_limit": track})
        law = partial(make_controller, mpc)
    loop = ClosedLoop(model, design, settings.force_limit, settings.setpoint, timing.substeps,
                      estimator, law)
    criteria = Criteria(args.horizon, args.settle_angle, fall, track)
    info = {"model": ctl.get("model", default("model")), "law": args.law,
            "n_links": model.n_links,
            "integral": settings.integral, "force_limit": settings.force_limit,
            "period": timing.period, "substeps": timing.substeps, "horizon": args.horizon,
            "settle_angle": args.settle_angle, "fall_angle": fall, "track_limit": track,
            "estimator": None if channels is None else
            {"measured": channels, "noise": "seeded" if args.noise_seed is not None
             else "none", "noise_seed": args.noise_seed}}
    return loop, criteria, info


# ---------------------------------------------------------------- progress
class ProgressBar:
    """``progress(done, total)``: a redrawn bar on a TTY, else a line per 10 %."""

    def __init__(self, stream: TextIO = sys.stderr, width: int = 40) -> None:
        """Write to ``stream`` (a bar only if it is a terminal)."""
        self.stream, self.width = stream, width
        self.tty = bool(getattr(stream, "isatty", lambda: False)())
        self._last = -1
        self._t0 = time.monotonic()

    def __call__(self, done: int, total: int) -> None:
        """Report ``done`` of ``total`` initial states simulated."""
        pct = int(100 * done / max(total, 1))
        if self.tty:
            fill = int(self.width * done / max(total, 1))
            self.stream.write(f"\rroa [{'#' * fill}{'.' * (self.width - fill)}] {pct:3d}% "
                              f"{time.monotonic() - self._t0:5.1f} s")
            if done >= total:
                self.stream.write("\n")
        elif pct // 10 > self._last // 10 or done >= total:
            self.stream.write(f"roa: {pct}% ({done}/{total})\n")
        self._last = pct
        self.stream.flush()


# --------------------------------------------------------------------- plot
def draw(grids: list[tuple[RoaGrid, Mapping[str, Any]]], path: str) -> None:
    """Heat maps of the stabilised sets, one panel per law, with the largest-angle marks."""
    fig, axes = plt.subplots(1, len(grids), figsize=(7.0 * len(grids), 5.6), dpi=120,
                             squeeze=False)
    for ax, (grid, info) in zip(axes[0], grids):
        _panel(ax, grid, info)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _panel(ax: Any, grid: RoaGrid, info: Mapping[str, Any]) -> None:
    a1, a2 = grid.axis1, grid.axis2
    h1, h2 = 0.5 * (a1[1] - a1[0]), 0.5 * (a2[1] - a2[0])
    ax.imshow(grid.stabilised.astype(float), origin="lower", aspect="auto",
              extent=(a1[0] - h1, a1[-1] + h1, a2[0] - h2, a2[-1] + h2),
              cmap=ListedColormap(["#eeeeee", "#2c7fb8"]), vmin=0.0, vmax=1.0,
              interpolation="nearest")
    ax.axhline(0.0, color="0.4", lw=0.6)
    ax.axvline(0.0, color="0.4", lw=0.6)
    for name, s in grid.largest.items():
        sign2 = {"theta1": 0.0, "symmetric": 1.0, "antisymmetric": -1.0}[name]
        ax.plot([-s, s], [-sign2 * s, sign2 * s], "o--", color="#d95f0e", ms=4, lw=1.0)
        ax.annotate(f"{name} {s:.3f} rad", (s, sign2 * s), textcoords="offset points",
                    xytext=(6, 4 if sign2 >= 0 else -12), color="#a63603", fontsize=8,
                    bbox={"boxstyle": "round,pad=0.2", "fc": "white", "ec": "none",
                          "alpha": 0.8})
    ax.set_xlabel(_LABELS.get(grid.labels[0], grid.labels[0]))
    ax.set_ylabel(_LABELS.get(grid.labels[1], grid.labels[1]))
    limit = f"|u| ≤ {info['force_limit']:g} N" if info["force_limit"] > 0 else "no force limit"
    feedback = "full state" if info["estimator"] is None else \
        "KF on " + ", ".join(info["estimator"]["measured"])
    law = {"lqr": "saturated LQR", "mpc": "MPC"}[info["law"]]
    if info["track_limit"] > 0:
        limit += f", |x| ≤ {info['track_limit']:g} m"
    ax.set_title(f"Region of attraction: {info['model']} ({info['integral']}), {law}, {limit}\n"
                 f"{feedback}, horizon {info['horizon']:g} s: "
                 f"{100 * grid.fraction:.1f} % of the grid stabilised", fontsize=10)
    ax.legend(handles=[Patch(color="#2c7fb8", label="stabilised"),
                       Patch(color="#eeeeee", label="not stabilised")],
              loc="upper right", fontsize=8, framealpha=0.9)


# ---------------------------------------------------------------------- CLI
def parse_args(argv: list[str] | None) -> argparse.Namespace:
    """Command-line options (see the module docstring)."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--model", choices=("single", "double", "triple"))
    p.add_argument("--params-file", help="ROS 2 params YAML (e.g. config/single.yaml)")
    p.add_argument("--grid", type=int, default=101, help="points per axis")
    p.add_argument("--horizon", type=float, default=5.0, help="simulated seconds per run")
    p.add_argument("--force-limit", type=float, help="N (0: none); overrides the file")
    p.add_argument("--track-limit", type=float, help="m (0: none); default: plant section")
    p.add_argument("--fall-angle", type=float, help="rad; default: plant section, else π/2")
    p.add_argument("--settle-angle", type=float, default=0.01, help="rad at the horizon")
    p.add_argument("--span", type=float, nargs=2, metavar=("S1", "S2"),
                   help="half-widths of the two axes (default per model)")
    p.add_argument("--estimator", action="store_true",
                   help="close the loop through a steady-state KF on the measured channels")
    p.add_argument("--noise-seed", type=int, help="seeded measurement noise (Vn) for the KF")
    p.add_argument("--law", choices=("lqr", "mpc", "both"), default="lqr",
                   help="saturated LQR/LQI, the constrained MPC (the file's mpc_* rows, the "
                        "same force and track limits; per sample, slow), or both side by side "
                        "with their area ratio")
    p.add_argument("--out", default="roa.png", help="heat-map PNG ('' to skip)")
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    """Run the sweep, print the JSON summary on stdout and write the PNG."""
    args = parse_args(argv)
    laws = ("lqr", "mpc") if args.law == "both" else (args.law,)
    summaries, grids = [], []
    for law in laws:
        args.law = law
        try:
            loop, criteria, info = build_loop(args)
        except (paramfile.ParamFileError, ConfigError) as exc:
            print(f"roa: {exc}", file=sys.stderr)
            return 2
        spans = tuple(args.span) if args.span else default_ranges(loop.model)
        t0 = time.monotonic()
        if loop.law is None:
            grid = region_of_attraction(loop, criteria, args.grid, spans, ProgressBar(),
                                        chunk=1024)
        else:   # per sample: the plane only (the largest-angle line searches cost 600 runs)
            grid = sweep_plane(loop, criteria, args.grid, spans, ProgressBar(), chunk=64)
        grids.append((grid, info))
        summaries.append({**info, **grid.summary(), "seconds": round(time.monotonic() - t0, 2)})
    summary = summaries[0] if len(laws) == 1 else {
        "lqr": summaries[0], "mpc": summaries[1],
        "area_mpc_over_lqr": summaries[1]["stabilised_fraction"]
        / summaries[0]["stabilised_fraction"] if summaries[0]["stabilised_fraction"] else None}
    if args.out:
        draw(grids, args.out)
        summary["png"] = args.out
    print(json.dumps(summary, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
