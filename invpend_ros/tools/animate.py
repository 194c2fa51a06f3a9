"""
Animate a recorded run: the cart and its poles, the force as an arrow, and the time.

Drawn from a run's CSV alone (:func:`invpend_ros.tools.harness_parts.table.write_csv`): the joints
come from the ``true_*`` columns, the link lengths from ``--link-lengths`` or else the default
model with that many links (:func:`invpend_ros.physics.model.default_model`).  The estimate, where
the CSV has it, is drawn as a translucent ghost.  Frames are sampled every ``speed / fps`` seconds
of run time, so the default 25 frames/s with ``speed = 1`` plays in real time.  ``.gif`` is written
with Pillow from frames blitted onto the drawn background (the axes, ticks and legend are drawn
once, not per frame), ``.mp4`` with matplotlib's ffmpeg writer where ffmpeg is installed.

Frames are at least :data:`MIN_WIDTH_PX` wide (a lower dpi is raised: the same picture, sharper).
The time and force line and the legend sit in a band above the axes, side by side or, where the
frame is too narrow for both, one above the other, so they never overlap each other or the
drawing; the axes hold what the run visits (the poles' heights over the run, the cart's travel),
so a balancing run leaves no empty lower half.
"""

from __future__ import annotations

from pathlib import Path
from typing import Iterable, Iterator, Mapping, Sequence

import matplotlib

matplotlib.use("Agg")

from matplotlib import animation  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from PIL import Image  # noqa: E402

from invpend_ros.physics.model import default_model  # noqa: E402
from invpend_ros.tools.harness_parts.table import table_state_names  # noqa: E402

#: Arrow length per newton, as a share of the total pole length.
ARROW_PER_N = 0.02
CART_WIDTH, CART_HEIGHT = 0.5, 0.25  # as a share of the total pole length
#: The narrowest frame written, px (``dpi`` is raised to reach it).
MIN_WIDTH_PX = 800
#: The widest clock text a frame can show (the band is laid out for it).
WIDEST_CLOCK = "t = -99999.99 s   u = -99999.99 N"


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
                 size: tuple[float, float] = (6.0, 3.6), dpi: float = 100.0) -> None:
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
        self.fig, self.ax = plt.subplots(figsize=size, dpi=dpi)
        self._build()

    def _build(self) -> None:
        total = float(self.lengths.sum())
        xc = self.true[:, 0][np.isfinite(self.true[:, 0])]
        lo, hi = (float(xc.min()), float(xc.max())) if xc.size else (0.0, 0.0)
        ys = np.cumsum(self.lengths * np.cos(self.true[:, 1:]), axis=1)
        ys = ys[np.isfinite(ys)]
        y_lo = min(-CART_HEIGHT * total - 0.15 * total, float(ys.min()) - 0.1 * total
                   if ys.size else 0.0)
        y_hi = max(0.5 * total, float(ys.max()) + 0.1 * total if ys.size else total)
        ax = self.ax
        ax.set_xlim(lo - 1.15 * total, hi + 1.15 * total)
        ax.set_ylim(y_lo, y_hi)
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
        self.clock = self.fig.text(0.01, 0.99, WIDEST_CLOCK, ha="left", va="top", fontsize=9,
                                   family="monospace")
        self.legend = None
        if self.est is not None:
            self.legend = self.fig.legend(handles=[self.poles, self.ghost], loc="upper right",
                                          bbox_to_anchor=(0.99, 0.995), ncol=2, fontsize=8,
                                          frameon=False, borderaxespad=0.0)
        self._layout()
        self.clock.set_text("")

    def _layout(self) -> None:
        """Reserve the band above the axes for the clock and the legend (never overlapping).

        The clock (laid out with :data:`WIDEST_CLOCK`) at the top left, the legend at the top
        right, or below the clock where the two do not fit side by side; the axes below them;
        then the data limits grown to the axes box's shape (equal scales, no blank margin).
        """
        fig = self.fig
        fig.tight_layout()
        renderer = fig.canvas.get_renderer()
        height = fig.bbox.height
        clock = self.clock.get_window_extent(renderer)
        low = clock.y0
        if self.legend is not None:
            legend = self.legend.get_window_extent(renderer)
            if legend.x0 < clock.x1 + 8:      # too narrow side by side: legend below the clock
                self.legend.set_bbox_to_anchor((0.99, (clock.y0 - 4) / height),
                                               transform=fig.transFigure)
                legend = self.legend.get_window_extent(renderer)
            low = min(low, legend.y0)
        fig.subplots_adjust(top=(low - 6) / height)
        self._fill_box()

    def _fill_box(self) -> None:
        """Grow the x or the y limits about their centre so 1 m is as long both ways."""
        ax = self.ax
        box = ax.get_position()
        w_px, h_px = box.width * self.fig.bbox.width, box.height * self.fig.bbox.height
        (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
        per_m = min(w_px / (x1 - x0), h_px / (y1 - y0))
        xc, yc = (x0 + x1) / 2, (y0 + y1) / 2
        half_w, half_h = w_px / per_m / 2, h_px / per_m / 2
        ax.set_xlim(xc - half_w, xc + half_w)
        ax.set_ylim(yc - half_h, yc + half_h)
        ax.set_aspect("equal", adjustable="box")

    def overlaps(self) -> list[str]:
        """Name the pairs of clock, legend and axes whose drawn extents overlap (none, drawn)."""
        renderer = self.fig.canvas.get_renderer()
        boxes = {"clock": self.clock.get_window_extent(renderer),
                 "axes": self.ax.get_tightbbox(renderer)}
        if self.legend is not None:
            boxes["legend"] = self.legend.get_window_extent(renderer)
        names = sorted(boxes)
        return [f"{a}/{b}" for i, a in enumerate(names) for b in names[i + 1:]
                if boxes[a].overlaps(boxes[b])]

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

    def frames(self, rows: Iterable[int]) -> Iterator[Image.Image]:
        """Yield the RGB frame of each row: the background drawn once, the moving parts blitted.

        Parameters
        ----------
        rows : iterable of int
            The rows to show (:func:`frame_rows`).

        Yields
        ------
        PIL.Image.Image
            One RGB frame of the figure's size in pixels.
        """
        moving = sorted([self.cart, self.poles, self.ghost, self.arrow, self.clock],
                        key=lambda artist: artist.get_zorder())
        for artist in moving:
            artist.set_animated(True)
        canvas = self.fig.canvas
        canvas.draw()
        background = canvas.copy_from_bbox(self.fig.bbox)
        size = canvas.get_width_height()
        try:
            for row in rows:
                canvas.restore_region(background)
                self.draw(int(row))
                for artist in moving:
                    self.fig.draw_artist(artist)
                yield Image.frombuffer("RGBA", size, canvas.buffer_rgba(), "raw", "RGBA", 0,
                                       1).convert("RGB")
        finally:
            for artist in moving:
                artist.set_animated(False)


def frame_dpi(width_in: float, dpi: float) -> float:
    """
    Return the dpi a frame ``width_in`` inches wide is written at.

    That is ``dpi``, raised (to a whole number) where the frame would be narrower than
    :data:`MIN_WIDTH_PX`.

    Parameters
    ----------
    width_in : float
        Frame width, inches.
    dpi : float
        The dpi asked for.

    Returns
    -------
    float
        ``max(dpi, ceil(MIN_WIDTH_PX / width_in))``.
    """
    return max(float(dpi), float(np.ceil(MIN_WIDTH_PX / width_in)))


def _palette(anim: RunAnimation, rows: np.ndarray, samples: int = 8) -> Image.Image:
    """One 256-colour palette for every frame, from ``samples`` frames spread over the run.

    Mapping each frame onto it is ~40 times faster than quantising each frame on its own, and
    the colours do not flicker from frame to frame.
    """
    picks = rows[np.linspace(0, len(rows) - 1, min(samples, len(rows))).round().astype(int)]
    shots = list(anim.frames(picks))
    w, h = shots[0].size
    sheet = Image.new("RGB", (w, h * len(shots)))
    for k, shot in enumerate(shots):
        sheet.paste(shot, (0, k * h))
    return sheet.quantize(256, method=Image.Quantize.FASTOCTREE)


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
    ``fps`` frames per second (GIF frame duration ``1000 / fps`` ms).  ``size`` is the frame
    in inches; ``dpi`` is raised where ``size[0] · dpi`` < :data:`MIN_WIDTH_PX`
    (:func:`frame_dpi`).
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".mp4" and not animation.writers.is_available("ffmpeg"):
        raise AnimationError("output: .mp4 needs ffmpeg, which is not installed (write a .gif)")
    if suffix not in (".gif", ".mp4"):
        raise AnimationError(f"output: expected a .gif or .mp4 file, got {path.name!r}")
    if not (np.isfinite(dpi) and dpi > 0):
        raise AnimationError(f"dpi: must be a positive number, got {dpi}")
    if not (len(size) == 2 and all(np.isfinite(v) and v > 0 for v in size)):
        raise AnimationError(f"size: expected two positive numbers (inches), got {list(size)}")
    dpi = frame_dpi(size[0], dpi)
    anim = RunAnimation(table, lengths, size, dpi)
    rows = frame_rows(anim.t, fps, speed, start, end)
    try:
        if suffix == ".gif":
            palette = _palette(anim, rows)
            frames = [im.quantize(palette=palette, dither=Image.Dither.NONE)
                      for im in anim.frames(rows)]
            frames[0].save(path, save_all=True, append_images=frames[1:],
                           duration=int(1000 / fps), loop=0)
        else:
            movie = animation.FuncAnimation(anim.fig, anim.draw, frames=rows, blit=False,
                                            cache_frame_data=False, repeat=False)
            movie.save(path, writer=animation.FFMpegWriter(fps=fps), dpi=dpi)
    finally:
        plt.close(anim.fig)
    return path
