"""
Animate a recorded run: the cart and its poles, the force as an arrow, and the time.

Drawn from a run's CSV alone (:func:`invpend_ros.tools.harness_parts.table.write_csv`): the joints
come from the ``true_*`` columns, the link lengths from ``--link-lengths`` or else the default
model with that many links (:func:`invpend_ros.physics.model.default_model`).  The estimate, where
the CSV has it, is drawn as a translucent ghost.  Frames are sampled every ``speed / fps`` seconds
of run time, so the default 25 frames/s with ``speed = 1`` plays in real time.  ``.gif`` is written
with matplotlib's Pillow writer, ``.mp4`` with its ffmpeg writer where ffmpeg is installed.
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping, Sequence

import matplotlib

matplotlib.use("Agg")

from matplotlib import animation  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from invpend_ros.physics.model import default_model  # noqa: E402
from invpend_ros.tools.harness_parts.table import table_state_names  # noqa: E402

#: Arrow length per newton, as a share of the total pole length.
ARROW_PER_N = 0.02
CART_WIDTH, CART_HEIGHT = 0.5, 0.25  # as a share of the total pole length


class AnimationError(ValueError):
    """The run or the options cannot be animated (the message names what and why)."""


def link_points(x_cart: float, theta: Sequence[float],
                lengths: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """
    Pivot and link-end positions of the pendulum (docs/physics.md conventions).

    Returns ``(xs, ys)`` of length N + 1: the pivot on the cart at ``(x_cart, 0)``, then the
    end of link i at ``x_{i-1} + L_i sin θ_i``, ``y_{i-1} + L_i cos θ_i`` (θ absolute, from
    the upward vertical, positive towards +x).
    """
    theta = np.asarray(theta, dtype=float)
    L = np.asarray(lengths, dtype=float)
    xs = x_cart + np.concatenate([[0.0], np.cumsum(L * np.sin(theta))])
    ys = np.concatenate([[0.0], np.cumsum(L * np.cos(theta))])
    return xs, ys


def frame_rows(t: np.ndarray, fps: float, speed: float,
               start: float | None = None, end: float | None = None) -> np.ndarray:
    """
    Row index shown in each frame: the last sample at or before the frame's run time.

    Frame k shows run time ``start + k · speed / fps`` (k = 0 … while ≤ ``end``).
    """
    if not (np.isfinite(fps) and fps > 0):
        raise AnimationError(f"fps: must be a positive number, got {fps}")
    if not (np.isfinite(speed) and speed > 0):
        raise AnimationError(f"speed: must be a positive number, got {speed}")
    t0 = float(t[0]) if start is None else float(start)
    t1 = float(t[-1]) if end is None else float(end)
    if t1 < t0:
        raise AnimationError(f"end: must not be before start ({t1:g} < {t0:g} s)")
    n = int(np.floor((t1 - t0) * fps / speed + 1e-9)) + 1
    times = t0 + np.arange(n) * speed / fps
    rows = np.searchsorted(t, times + 1e-9, side="right") - 1
    return np.clip(rows, 0, len(t) - 1)


class RunAnimation:
    """The figure of one run and the artists each frame updates (see :meth:`draw`)."""

    def __init__(self, table: Mapping[str, np.ndarray], lengths: Sequence[float] | None = None,
                 size: tuple[float, float] = (6.0, 3.6)) -> None:
        """Build the figure for ``table`` (a run's per-step table)."""
        names = table_state_names(table)
        if not names or "t" not in table or len(table["t"]) == 0:
            raise AnimationError("the CSV has no t and true_* columns (not a run CSV?)")
        n = len(names) // 2  # cart + links
        self.lengths = np.asarray(lengths if lengths is not None
                                  else _default_lengths(n - 1), dtype=float)
        valid = np.isfinite(self.lengths) & (self.lengths > 0)
        if self.lengths.shape != (n - 1,) or not np.all(valid):
            raise AnimationError(f"link-lengths: expected {n - 1} positive numbers, got "
                                 f"{np.atleast_1d(self.lengths).tolist()}")
        self.t = np.asarray(table["t"], dtype=float)
        self.true = np.column_stack([table[f"true_{s}"] for s in names[:n]])
        est = [table.get(f"est_{s}") for s in names[:n]]
        self.est = (np.column_stack(est) if all(e is not None for e in est) else None)
        self.force = np.asarray(table.get("force", np.full(len(self.t), np.nan)), dtype=float)
        self.fig, self.ax = plt.subplots(figsize=size)
        self._build()

    def _build(self) -> None:
        total = float(self.lengths.sum())
        xc = self.true[:, 0][np.isfinite(self.true[:, 0])]
        lo, hi = (float(xc.min()), float(xc.max())) if xc.size else (0.0, 0.0)
        ax = self.ax
        ax.set_xlim(lo - 1.15 * total, hi + 1.15 * total)
        ax.set_ylim(-1.15 * total, 1.15 * total)
        ax.set_aspect("equal")
        ax.axhline(0.0, color="0.6", lw=0.8)
        ax.set_xlabel("x [m]")
        w, h = CART_WIDTH * total, CART_HEIGHT * total
        self.cart = plt.Rectangle((0.0, -h / 2), w, h, color="0.35", zorder=2)
        ax.add_patch(self.cart)
        self.ghost, = ax.plot([], [], "o-", color="tab:blue", lw=3, ms=5, alpha=0.3, zorder=3,
                              label="estimate")
        self.poles, = ax.plot([], [], "o-", color="black", lw=3, ms=5, zorder=4, label="true")
        self.arrow = ax.quiver([0.0], [0.0], [0.0], [0.0], color="tab:red", angles="xy",
                               scale_units="xy", scale=1.0, width=0.008, zorder=5)
        self.clock = ax.text(0.02, 0.95, "", transform=ax.transAxes, va="top", fontsize=9)
        if self.est is not None:
            ax.legend(loc="upper right", fontsize=8)
        self.fig.tight_layout()

    def draw(self, row: int) -> list:
        """Show sample ``row``: cart, poles, ghost estimate, force arrow, time; return artists."""
        total = float(self.lengths.sum())
        x, theta = self.true[row, 0], self.true[row, 1:]
        self.cart.set_x(x - CART_WIDTH * total / 2)
        self.poles.set_data(*link_points(x, theta, self.lengths))
        if self.est is not None and np.isfinite(self.est[row]).all():
            self.ghost.set_data(*link_points(self.est[row, 0], self.est[row, 1:], self.lengths))
        else:
            self.ghost.set_data([], [])
        u = self.force[row] if np.isfinite(self.force[row]) else 0.0
        self.arrow.set_offsets([[x, -CART_HEIGHT * total]])
        self.arrow.set_UVC([u * ARROW_PER_N * total], [0.0])
        self.clock.set_text(f"t = {self.t[row]:6.2f} s   u = {u:+7.2f} N")
        return [self.cart, self.poles, self.ghost, self.arrow, self.clock]


def _default_lengths(n_links: int) -> np.ndarray:
    if n_links not in (1, 2, 3):
        raise AnimationError(f"link-lengths: required for {n_links} links (defaults: 1-3)")
    return np.asarray(default_model(n_links).link_lengths, dtype=float)


def animate(table: Mapping[str, np.ndarray], path: str | Path, fps: float = 25.0,
            speed: float = 1.0, lengths: Sequence[float] | None = None, dpi: float = 80.0,
            size: tuple[float, float] = (6.0, 3.6), start: float | None = None,
            end: float | None = None) -> Path:
    """
    Write the animation of a run to ``path`` (``.gif``: Pillow; ``.mp4``: ffmpeg).

    Frame k shows the sample at run time ``start + k · speed / fps``; the file plays at
    ``fps`` frames per second (GIF frame duration ``1000 / fps`` ms).
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".gif":
        writer: animation.AbstractMovieWriter = animation.PillowWriter(fps=fps)
    elif suffix == ".mp4":
        if not animation.writers.is_available("ffmpeg"):
            raise AnimationError("output: .mp4 needs ffmpeg, which is not installed "
                                 "(write a .gif)")
        writer = animation.FFMpegWriter(fps=fps)
    else:
        raise AnimationError(f"output: expected a .gif or .mp4 file, got {path.name!r}")
    if not (np.isfinite(dpi) and dpi > 0):
        raise AnimationError(f"dpi: must be a positive number, got {dpi}")
    anim = RunAnimation(table, lengths, size)
    rows = frame_rows(anim.t, fps, speed, start, end)
    try:
        movie = animation.FuncAnimation(anim.fig, anim.draw, frames=rows, blit=False,
                                        cache_frame_data=False, repeat=False)
        movie.save(path, writer=writer, dpi=dpi)
    finally:
        plt.close(anim.fig)
    return path
