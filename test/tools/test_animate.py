"""Animations of recorded runs (tools/animate.py, ``plot --animate``) from a simulated CSV."""

import math

import numpy as np
from PIL import Image
import pytest

from invpend_ros.physics.integrate import zoh_step
from invpend_ros.physics.model import default_double, default_model
from invpend_ros.tools import plot
from invpend_ros.tools.animate import (frame_dpi, frame_rows, MIN_WIDTH_PX, RunAnimation,
                                       WIDEST_CLOCK)
from invpend_ros.tools.harness_parts.table import read_csv, state_names, write_csv

PERIOD = 0.01  # 100 Hz rows
STEPS = 150    # 1.5 s of run
MODELS = {1: 'single', 2: 'double', 3: 'triple'}


def _table(steps=STEPS, links=2, hanging=False):
    """Simulate 1.5 s of the default double (or single, triple) pendulum, pushed, as a run's CSV.

    ``hanging``: the first link starts near the downward vertical (a swing-up's start).
    """
    model = default_double() if links == 2 else default_model(links)
    angles = [3.0 if hanging else 0.2, -0.1, 0.05][:links]
    x0 = np.array([0.1, *angles, *np.zeros(links + 1)])
    us = 5.0 * np.sin(0.2 * np.arange(steps))
    xs = [x0]
    for u in us[:-1]:
        xs.append(zoh_step(model.dynamics, xs[-1], u, PERIOD, 4))
    xs = np.array(xs)
    table = {'t': np.arange(steps) * PERIOD, 'stamp_ns': np.arange(steps) * 10_000_000}
    for i, name in enumerate(state_names(model.joint_names())):
        table[f'true_{name}'] = xs[:, i]
        table[f'est_{name}'] = xs[:, i] + 0.01
    table['force'] = us
    return table


@pytest.fixture
def run_csv(tmp_path):
    return write_csv(tmp_path / 'run.csv', _table())


def test_gif_has_one_frame_per_25th_second_at_40_ms(run_csv, tmp_path):
    """1.49 s of run at 25 frames/s, speed 1: frames at 0, 0.04, … 1.48 s → 38, 40 ms each."""
    out = tmp_path / 'run.gif'
    assert plot.main([str(run_csv), '--animate', '-o', str(out), '--dpi', '40']) == 0
    with Image.open(out) as gif:
        assert gif.n_frames == math.floor((STEPS - 1) * PERIOD * 25 + 1e-9) + 1 == 38
        durations = []
        for k in range(gif.n_frames):
            gif.seek(k)
            durations.append(gif.info['duration'])
    assert set(durations) == {40}


def test_speed_two_halves_the_frames(run_csv, tmp_path):
    """Twice real time: a frame every 0.08 s of run → 19 frames for 1.49 s."""
    out = tmp_path / 'fast.gif'
    assert plot.main([str(run_csv), '--animate', '-o', str(out), '--dpi', '40',
                      '--speed', '2']) == 0
    with Image.open(out) as gif:
        assert gif.n_frames == 19


def test_frame_shows_the_model_kinematics(run_csv):
    """Frame k draws the joints of the row at t = k/25 s, against the link geometry by hand."""
    table = read_csv(run_csv)
    anim = RunAnimation(table)
    rows = frame_rows(anim.t, 25.0, 1.0)
    assert list(rows[:4]) == [0, 4, 8, 12]
    L1, L2 = default_double().link_lengths
    for k in (5, 20, 37):
        anim.draw(rows[k])
        r = 4 * k
        x, th1, th2 = (table[f'true_{n}'][r] for n in ('cart_position', 'pole1_angle',
                                                       'pole2_angle'))
        # Absolute angles from the upward vertical, positive towards +x (docs/physics.md):
        # elbow = pivot + L1·(sin θ1, cos θ1), tip = elbow + L2·(sin θ2, cos θ2).
        elbow = (x + L1 * math.sin(th1), L1 * math.cos(th1))
        tip = (elbow[0] + L2 * math.sin(th2), elbow[1] + L2 * math.cos(th2))
        xs, ys = anim.poles.get_data()
        np.testing.assert_allclose(np.c_[xs, ys], [(x, 0.0), elbow, tip], atol=1e-12)
        assert anim.clock.get_text().startswith(f't = {0.04 * k:6.2f} s')
        ux, _ = anim.arrow.U[0], anim.arrow.V[0]
        assert math.copysign(1.0, ux) == math.copysign(1.0, table['force'][r]) or ux == 0.0
        gx, _ = anim.ghost.get_data()
        assert gx[0] == pytest.approx(x + 0.01)


@pytest.mark.parametrize('args, reason', [
    (['--speed', '0'], 'speed: must be a positive number'),
    (['--link-lengths', '1.0'], 'link-lengths: expected 2 positive numbers'),
    (['--start', '1.0', '--end', '0.5'], 'end: must not be before start'),
])
def test_bad_options_are_one_line_and_exit_2(run_csv, tmp_path, capsys, args, reason):
    out = tmp_path / 'x.gif'
    assert plot.main([str(run_csv), '--animate', '-o', str(out), *args]) == 2
    err = capsys.readouterr().err
    assert reason in err and err.count('\n') == 1 and not out.exists()


def test_unknown_format_is_refused(run_csv, tmp_path, capsys):
    assert plot.main([str(run_csv), '--animate', '-o', str(tmp_path / 'x.avi')]) == 2
    assert 'expected a .gif or .mp4' in capsys.readouterr().err


def test_mp4_needs_ffmpeg(run_csv, tmp_path, capsys):
    """.mp4 is written with ffmpeg where it is installed, else refused in one line."""
    from matplotlib import animation
    out = tmp_path / 'run.mp4'
    code = plot.main([str(run_csv), '--animate', '-o', str(out), '--dpi', '40'])
    if animation.writers.is_available('ffmpeg'):
        assert code == 0 and out.stat().st_size > 0
    else:
        assert code == 2 and not out.exists()
        assert '.mp4 needs ffmpeg, which is not installed' in capsys.readouterr().err


@pytest.mark.parametrize('links', sorted(MODELS))
def test_gif_is_at_least_800_px_wide_with_the_clock_clear_of_the_legend(tmp_path, links):
    """``plot --animate`` with its defaults (6 × 3.6 in, 80 dpi): ≥ 800 px for every model.

    And in the frames drawn (the first, the last, and the widest clock text there can be):
    the "t = … u = … N" line, the legend and the axes (with their labels) never overlap, the
    line sits above the axes, and a balancing run leaves no empty lower half (the pivot in the
    lower 40 % of the drawing).
    """
    table = _table(steps=12, links=links)
    csv = write_csv(tmp_path / 'run.csv', table)
    out = tmp_path / 'run.gif'
    assert plot.main([str(csv), '--animate', '-o', str(out)]) == 0
    with Image.open(out) as gif:
        assert gif.width >= MIN_WIDTH_PX == 800, (MODELS[links], gif.size)
        assert gif.n_frames == 3
    anim = RunAnimation(table, size=(6.0, 3.6), dpi=frame_dpi(6.0, 80.0))
    renderer = anim.fig.canvas.get_renderer()
    for row in (0, len(table['t']) - 1, None):
        if row is None:
            anim.clock.set_text(WIDEST_CLOCK)
        else:
            anim.draw(row)
        anim.fig.canvas.draw()
        assert anim.overlaps() == [], (MODELS[links], row)
        clock = anim.clock.get_window_extent(renderer)
        assert clock.y0 >= anim.ax.get_tightbbox(renderer).y1, (MODELS[links], row)
        assert clock.x0 >= 0 and clock.x1 <= anim.fig.bbox.width
    y0, y1 = anim.ax.get_ylim()
    assert (0.0 - y0) / (y1 - y0) < 0.4, (MODELS[links], y0, y1)


def test_narrow_frame_puts_the_legend_under_the_clock(tmp_path):
    """``--size 3 3``: too narrow for both side by side; still ≥ 800 px, nothing overlaps."""
    table = _table(steps=4, links=3)
    csv = write_csv(tmp_path / 'run.csv', table)
    out = tmp_path / 'narrow.gif'
    assert plot.main([str(csv), '--animate', '-o', str(out), '--size', '3', '3']) == 0
    with Image.open(out) as gif:
        assert gif.width >= 800
    anim = RunAnimation(table, size=(3.0, 3.0), dpi=frame_dpi(3.0, 80.0))
    anim.clock.set_text(WIDEST_CLOCK)
    anim.fig.canvas.draw()
    renderer = anim.fig.canvas.get_renderer()
    assert anim.overlaps() == []
    assert anim.legend.get_window_extent(renderer).y1 <= anim.clock.get_window_extent(
        renderer).y0


def test_swing_up_shows_the_hanging_poles(tmp_path):
    """A run that hangs below the track: the axes reach down past the hanging tip."""
    table = _table(steps=4, links=1, hanging=True)
    anim = RunAnimation(table)
    y0, _ = anim.ax.get_ylim()
    assert y0 < -0.95 * default_model(1).link_lengths[0]


def test_frame_dpi_raises_a_low_dpi_only():
    assert frame_dpi(6.0, 80.0) == 134.0 and 6.0 * 134.0 >= 800
    assert frame_dpi(6.0, 200.0) == 200.0
    assert frame_dpi(10.0, 80.0) == 80.0


def test_blitted_frame_is_the_fully_drawn_frame():
    """The GIF's frames (background once, moving parts blitted) match a full redraw."""
    table = _table(steps=30, links=2)
    anim = RunAnimation(table, size=(6.0, 3.6), dpi=frame_dpi(6.0, 80.0))
    blitted = [np.asarray(im, dtype=float) for im in anim.frames([0, 29])]
    for row, frame in zip((0, 29), blitted):
        anim.draw(row)
        anim.fig.canvas.draw()
        full = np.asarray(anim.fig.canvas.buffer_rgba(), dtype=float)[..., :3]
        assert frame.shape == full.shape
        assert np.abs(frame - full).mean() < 0.5, row
