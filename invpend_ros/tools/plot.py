"""
Draw a run: states vs estimates with ±2σ bands, the force with its limits, latencies.

Headless (matplotlib's Agg backend).  The ``plot`` CLI redraws a figure from a run's CSV::

    python -m invpend_ros.tools.plot runs/X/run.csv -o fig.png
    python -m invpend_ros.tools.plot runs/X/run.csv --animate -o run.gif

The force limit comes from ``--force-limit``, else from the ``summary.json`` next to the CSV.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Mapping, Sequence

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from invpend_ros.tools.harness_parts.table import read_csv, table_state_names  # noqa: E402

_UNITS = {"position": "m", "angle": "rad", "velocity": "m/s"}


def _label(name: str) -> str:
    """Axis label of a state such as ``pole1_velocity`` (angular rates in rad/s)."""
    body, kind = name.rsplit("_", 1)
    unit = _UNITS.get(kind, "")
    if body != "cart" and kind == "velocity":
        unit = "rad/s"
    return f"{body} {kind} [{unit}]"


def _fit_ylim(ax: plt.Axes, series: Sequence[np.ndarray]) -> None:
    """Scale to the states, not to a wide initial ±2σ band (the band is clipped)."""
    vals = np.concatenate([np.asarray(v, dtype=float) for v in series])
    vals = vals[np.isfinite(vals)]
    if vals.size == 0:
        return
    lo, hi = float(vals.min()), float(vals.max())
    pad = max(0.15 * (hi - lo), 1e-3)
    ax.set_ylim(lo - pad, hi + pad)


def _state_axes(axes: Sequence, table: Mapping[str, np.ndarray], names: Sequence[str]) -> None:
    t = table["t"]
    for ax, name in zip(axes, names):
        true = table[f"true_{name}"]
        ax.plot(t, true, color="black", lw=1.2, label="true")
        est = table.get(f"est_{name}")
        if est is not None and np.isfinite(est).any():
            ax.plot(t, est, color="tab:blue", lw=1.0, ls="--", label="estimate")
            var = table.get(f"var_{name}")
            if var is not None and np.isfinite(var).any():
                sd = 2.0 * np.sqrt(np.clip(var, 0.0, None))
                ax.fill_between(t, est - sd, est + sd, color="tab:blue", alpha=0.2, lw=0,
                                label="±2σ")
        meas = table.get(f"meas_{name}")
        if meas is not None and np.isfinite(meas).any():
            ax.plot(t, meas, ".", color="tab:orange", ms=2, alpha=0.5, label="measured")
        if name == "cart_position" and "setpoint" in table:
            ax.plot(t, table["setpoint"], color="tab:green", lw=0.8, ls=":", label="setpoint")
        _fit_ylim(ax, [true, est if est is not None else true])
        ax.set_ylabel(_label(name))
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8, ncol=2)


def _force_axis(ax: plt.Axes, table: Mapping[str, np.ndarray], limit: float | None) -> None:
    t = table["t"]
    if "force" in table:
        ax.plot(t, table["force"], color="tab:red", lw=1.0, label="controller force")
    for col, colour, name in (("disturbance_force", "tab:orange", "push on the cart [N]"),
                              ("disturbance_torque", "tab:green", "push torque.z [N m]")):
        if col in table and np.any(np.nan_to_num(table[col]) != 0):
            ax.step(t, table[col], where="pre", color=colour, lw=1.0, label=name)
    if limit:
        for sign in (1, -1):
            ax.axhline(sign * limit, color="gray", ls="--", lw=0.8,
                       label="force limit" if sign > 0 else None)
    ax.set_ylabel("force [N]")
    ax.set_xlabel("t [s]")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)


def _latency_axis(ax: plt.Axes, table: Mapping[str, np.ndarray]) -> None:
    lat = np.asarray(table.get("latency_ms", np.zeros(0)), dtype=float)
    lat = lat[np.isfinite(lat)]
    if lat.size == 0:
        ax.text(0.5, 0.5, "no latency samples", ha="center", va="center",
                transform=ax.transAxes)
    else:
        p50, p99 = np.percentile(lat, [50, 99])
        top = 1.5 * float(np.percentile(lat, 99.5))  # a stray start-up step must not hide all
        shown = lat[lat <= top]
        ax.hist(shown, bins=min(60, max(10, shown.size // 20)), color="tab:purple", alpha=0.8)
        for v, ls, name in ((p50, "-", "p50"), (p99, "--", "p99")):
            ax.axvline(v, color="black", ls=ls, lw=0.8, label=f"{name} {v:.3g} ms")
        hidden = lat.size - shown.size
        if hidden:
            ax.text(0.98, 0.95, f"{hidden} step(s) > {top:.3g} ms not shown (max "
                    f"{lat.max():.3g} ms)", ha="right", va="top", fontsize=8,
                    transform=ax.transAxes)
        ax.legend(loc="center right", fontsize=8)
        ax.set_title("latency per step (recorder: force arrival − measurement publish)",
                     fontsize=9)
    ax.set_xlabel("latency [ms]")
    ax.set_ylabel("steps")
    ax.grid(True, alpha=0.3)


def plot_table(table: Mapping[str, np.ndarray], path: str | Path,
               force_limit: float | None = None, title: str | None = None) -> Path:
    """
    Draw a run's per-step table to a PNG (:func:`~.harness_parts.table.write_csv` writes it).

    One row per joint (position or angle on the left, velocity on the right), then the force
    and the latency histogram.
    """
    names = table_state_names(table)
    n_q = len(names) // 2
    fig, axes = plt.subplots(n_q + 1, 2, figsize=(12, 2.6 * (n_q + 1)), squeeze=False)
    _state_axes([axes[i, 0] for i in range(n_q)] + [axes[i, 1] for i in range(n_q)], table,
                names)
    for i in range(n_q):
        axes[i, 0].sharex(axes[n_q, 0])
        axes[i, 1].sharex(axes[n_q, 0])
    _force_axis(axes[n_q, 0], table, force_limit)
    _latency_axis(axes[n_q, 1], table)
    if title:
        fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _summary(csv_path: Path) -> dict:
    """Read the run's ``summary.json`` next to the CSV (``{}`` when absent or unreadable)."""
    try:
        s = json.loads(csv_path.with_name("summary.json").read_text())
    except (OSError, ValueError):
        return {}
    return s if isinstance(s, dict) else {}


def main(argv: Sequence[str] | None = None) -> int:
    """Redraw the figure of a run from its CSV (the ``plot`` console script)."""
    ap = argparse.ArgumentParser(prog="plot", description=__doc__.split("\n\n")[0].strip())
    ap.add_argument("csv", type=Path, help="a run's run.csv")
    ap.add_argument("-o", "--output", type=Path,
                    help="PNG to write (default: run.png next to the CSV)")
    ap.add_argument("--force-limit", type=float,
                    help="draw ±limit on the force plot (default: from summary.json)")
    ap.add_argument("--title", help="figure title (default: the CSV path and the verdict)")
    anim = ap.add_argument_group("animation (tools/animate.py)")
    anim.add_argument("--animate", action="store_true",
                      help="write an animation (-o run.gif, or .mp4 where ffmpeg exists)")
    anim.add_argument("--speed", type=float, default=1.0, help="run seconds per second (1)")
    anim.add_argument("--fps", type=float, default=25.0, help="frames per second (25)")
    anim.add_argument("--dpi", type=float, default=80.0, help="animation dpi (80)")
    anim.add_argument("--size", type=float, nargs=2, default=(6.0, 3.6), metavar=("W", "H"),
                      help="animation frame size in inches (6 3.6)")
    anim.add_argument("--link-lengths", type=float, nargs="+", metavar="L",
                      help="link lengths in m (default: the default model's)")
    anim.add_argument("--start", type=float, help="first run time shown, s")
    anim.add_argument("--end", type=float, help="last run time shown, s")
    args = ap.parse_args(argv)
    try:
        table = read_csv(args.csv)
    except (OSError, ValueError) as exc:
        print(f"plot: {exc}", file=sys.stderr)
        return 1
    if not table_state_names(table):
        print(f"plot: {args.csv}: no true_* columns (not a run CSV?)", file=sys.stderr)
        return 1
    if args.animate:
        return _animate(args, table)
    summary = _summary(args.csv)
    limit = args.force_limit
    if limit is None:
        try:
            limit = float(summary.get("force_limit") or 0.0) or None
        except (TypeError, ValueError):
            limit = None
    title = args.title
    if title is None:
        title = str(args.csv)
        if "stabilised" in summary:
            title += f" — {'stabilised' if summary['stabilised'] else 'not stabilised'}"
    out = plot_table(table, args.output or args.csv.with_name("run.png"), limit, title)
    print(out)
    return 0


def _animate(args: argparse.Namespace, table: Mapping[str, np.ndarray]) -> int:
    """Write the ``--animate`` output; a bad option is one line and exit code 2."""
    from invpend_ros.tools.animate import animate, AnimationError
    try:
        out = animate(table, args.output or args.csv.with_name("run.gif"), fps=args.fps,
                      speed=args.speed, lengths=args.link_lengths, dpi=args.dpi,
                      size=tuple(args.size), start=args.start, end=args.end)
    except AnimationError as exc:
        print(f"plot: {exc}", file=sys.stderr)
        return 2
    print(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
