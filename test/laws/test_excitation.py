"""The excitation signal: deterministic from seed and stamp, bounded, within the force limit."""

import numpy as np
import pytest

from invpend_ros.laws.excitation import Excitation, from_params
from invpend_ros.params.checks import ConfigError

T_NS = 10_000_000


def _values(e, n=2000):
    return np.array([e.value(k * T_NS) for k in range(n)])


def test_prbs_is_binary_held_and_reproducible():
    e = Excitation('prbs', 2.0, (0.2, 5.0), 3, 0.01)
    v = _values(e)
    assert set(np.unique(v)) == {-2.0, 2.0}
    assert e.hold == 10
    assert np.all(v.reshape(-1, 10) == v.reshape(-1, 10)[:, :1])   # held for 10 periods
    assert np.array_equal(v, _values(Excitation('prbs', 2.0, (0.2, 5.0), 3, 0.01)))
    assert not np.array_equal(v, _values(Excitation('prbs', 2.0, (0.2, 5.0), 4, 0.01)))
    assert abs(v.mean()) < 0.3                                      # balanced coin


def test_chirp_sweeps_the_band_within_the_amplitude():
    e = Excitation('chirp', 1.5, (0.5, 4.0), 0, 0.01)
    v = _values(e, 1000)
    assert np.abs(v).max() <= 1.5 and np.abs(v).max() > 1.4
    crossings = np.flatnonzero(np.diff(np.sign(v)) != 0)
    early, late = np.diff(crossings[:4]).mean(), np.diff(crossings[-4:]).mean()
    assert late < early / 3                                         # frequency rises


def test_none_is_zero_and_the_sum_is_clipped():
    assert _values(Excitation(), 50).tolist() == [0.0] * 50
    e = Excitation('prbs', 5.0, (0.2, 5.0), 0, 0.01)
    total, s = e.add(38.0, 0, 40.0)
    assert abs(s) == 5.0 and total == min(38.0 + s, 40.0)


def test_bad_values_name_the_parameter():
    with pytest.raises(ConfigError, match='^excitation:'):
        Excitation('sine')
    with pytest.raises(ConfigError, match='^excitation_amplitude'):
        Excitation('prbs', -1.0)
    with pytest.raises(ConfigError, match='^excitation_band'):
        from_params({'excitation': 'prbs', 'excitation_band': [1.0]}, 0.01)
    with pytest.raises(ConfigError, match='^excitation_band'):
        Excitation('chirp', 1.0, (3.0, 1.0))
    assert from_params({}, 0.01) == Excitation(period=0.01)
