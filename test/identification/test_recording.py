"""Messages onto the sample grid: channels by the contract layout, gaps, held forces, pushes."""

from types import SimpleNamespace as NS

import numpy as np
import pytest

from invpend_ros.identification.recording import from_messages

T = 0.01


def _hdr(k):
    ns = int(round(k * T * 1e9))
    return NS(stamp=NS(sec=ns // 10**9, nanosec=ns % 10**9))


def _meas(k, x, th):
    return NS(header=_hdr(k), name=['cart', 'pole1'], position=[x, th], velocity=[])


def _force(k, u):
    return NS(header=_hdr(k), wrench=NS(force=NS(x=u), torque=NS(z=0.0)))


def test_grid_gaps_and_held_forces():
    meas = [_meas(k, 0.1 * k, -0.01 * k) for k in range(20) if k != 5]
    forces = [_force(k, float(k)) for k in range(20) if k not in (7, 8)]
    push = [NS(header=_hdr(4), wrench=NS(force=NS(x=3.0), torque=NS(z=-0.5)))]
    rec = from_messages(meas[::-1], forces, ('cart_position', 'pole1_angle'), 1, T, push)
    assert rec.n == 20 and rec.has_push and rec.true_state is None
    assert np.isnan(rec.y[5]).all() and np.allclose(rec.y[6], [0.6, -0.06])
    assert rec.u[7] == rec.u[8] == 6.0 and rec.u[9] == 9.0
    assert rec.push[3].tolist() == [3.0, 0.5] and not rec.push[4].any()   # torque.z sign


def test_missing_topic_is_refused():
    with pytest.raises(ValueError, match='no force'):
        from_messages([_meas(0, 0.0, 0.0)], [], ('cart_position',), 1, T)
