"""The controller's margins hook: the analysis of the loop as designed, its report and warnings."""

import math
from pathlib import Path

import numpy as np
import pytest

from invpend_ros.assembly import design_margins as dm
from invpend_ros.analysis.margins import analyse
from invpend_ros.params.checks import ConfigError
from invpend_ros.assembly.designed_loop import build_controller
from invpend_ros.assembly.designed_loop import configured_loop
from invpend_ros.params.files import loop_params


def loop_of(path, time_mode='lockstep'):
    """Build the configured loop of a params file, as ``robustness`` does."""
    return configured_loop(**loop_params(path, time_mode))


ROOT = Path(__file__).resolve().parents[2]


def _controller(name, **extra):
    values = {**loop_params(str(ROOT / 'config' / name))['controller'],
              'time_mode': 'lockstep', **extra}
    return values, build_controller({**_defaults(), **values}).design


def _defaults():
    from invpend_ros.params.schema import for_node
    return {p.name: p.default for p in for_node('controller')}


def _noise(name):
    est = loop_params(str(ROOT / 'config' / name))['estimator']
    return {'Vd': est.get('Vd'), 'Vn': est.get('Vn')}


@pytest.mark.parametrize('name', ['single.yaml', 'double.yaml'])
def test_margins_are_those_of_the_configured_loop(name):
    """With the estimator's Vd/Vn the hook gives robustness's margins of the same file."""
    values, design = _controller(name)
    m = dm.design_margins(values, design, _noise(name))
    ref = analyse(loop_of(str(ROOT / 'config' / name)).loop)
    assert m.noise == dm.FROM_ESTIMATOR and m.seconds > 0
    assert m.robustness == ref


def test_without_the_estimator_the_defaults_are_used_and_said():
    values, design = _controller('single.yaml')
    m = dm.design_margins(values, design, None)
    assert m.noise == dm.FROM_DEFAULTS
    d = dm.diagnostics_values(m)
    assert d['margins_noise'] == dm.FROM_DEFAULTS and d['sensitivity_peak'] > 1


def test_a_known_delay_is_the_loop_designed_for_it():
    values, design = _controller('single_full_state.yaml', actuation_delay=0.02)
    assert design.delay == 0.02 and design.K_u.size == 2
    m = dm.design_margins(values, design, _noise('single_full_state.yaml'))
    assert m.design_delay == 0.02 and m.robustness.spectral_radius < 1
    assert m.robustness.delay_margin_s > 0.05      # still tolerates more delay


def test_warnings_for_ms_and_latency():
    values, design = _controller('single.yaml')
    m = dm.design_margins(values, design, _noise('single.yaml'))
    dmargin = m.robustness.delay_margin_s
    assert any(w.startswith('Ms ') for w in dm.warnings(m, math.nan))   # single: Ms ≈ 150
    assert not any('latency' in w for w in dm.warnings(m, 0.5 * dmargin))
    assert any('latency' in w for w in dm.warnings(m, 2 * dmargin))
    full_values, full = _controller('single_full_state.yaml')
    assert dm.warnings(dm.design_margins(full_values, full, _noise('single_full_state.yaml')),
                       0.001) == []


def test_diagnostics_before_any_analysis_and_infinite_margins():
    d = dm.diagnostics_values(None)
    assert math.isnan(d['delay_margin_s']) and d['margins_noise'] == 'not analysed yet'
    values, design = _controller('single_full_state.yaml')
    m = dm.design_margins(values, design, None)
    r = m.robustness.__class__(**{**m.robustness.__dict__, 'gain_margin': (None, None),
                                  'delay_margin_s': None})
    d = dm.diagnostics_values(dm.Margins(r, 0.0, 'x', 0.0))
    assert d['gain_margin_lower'] == math.inf and d['delay_margin_s'] == math.inf


def test_worker_keeps_only_the_newest_request():
    values, design = _controller('single.yaml')
    _, full = _controller('single_full_state.yaml')
    full_values = loop_params(str(ROOT / 'config' / 'single_full_state.yaml'))['controller']
    w = dm.MarginsWorker()
    try:
        first = w.submit(values, design, None)
        w.submit(full_values, full, None).result(timeout=60)
        assert first.done()
    finally:
        w.close()
    assert w.latest is not None and w.latest.robustness.sensitivity_peak < 6
    assert np.isclose(w.latest.robustness.sensitivity_peak,
                      dm.design_margins(full_values, full, None).robustness.sensitivity_peak)


def test_a_refused_noise_is_an_error_not_a_crash():
    values, design = _controller('single.yaml')
    w = dm.MarginsWorker()
    w.submit(values, design, {'Vd': [-1.0] * 4, 'Vn': None}).result(timeout=60)
    w.close()
    assert w.latest is None and w.error.startswith('ConfigError: Vd')
    with pytest.raises(ConfigError):
        dm.design_margins(values, design, {'Vd': [-1.0] * 4})


def _layered(tmp_path, name, shared, plant):
    import yaml

    data = yaml.safe_load((ROOT / 'config' / name).read_text())
    data['/**']['ros__parameters'].update(shared)
    data.setdefault('/**/plant', {'ros__parameters': {}})['ros__parameters'].update(plant)
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data))
    return str(path)


def test_why_an_unknown_delay_fails_single_and_a_known_one_does_not(tmp_path):
    """single.yaml: delay margin 7.8 ms < 2T, so 2T unknown is unstable; known it is not."""
    nominal = analyse(loop_of(str(ROOT / 'config' / 'single.yaml')).loop)
    assert nominal.delay_margin_s < 0.01
    unknown = loop_of(_layered(tmp_path, 'single.yaml', {}, {'actuation_delay': 0.02})).loop
    assert unknown.design_delay == 0.0 and unknown.plant_delay == 0.02
    assert unknown.spectral_radius() > 1.0
    known = loop_of(_layered(tmp_path, 'single.yaml', {'actuation_delay': 0.02}, {})).loop
    assert known.design_delay == known.plant_delay == 0.02
    assert known.spectral_radius() < 1.0
    full = loop_of(_layered(tmp_path, 'single_full_state.yaml', {},
                            {'actuation_delay': 0.02})).loop
    assert full.spectral_radius() < 1.0     # 2T is inside the full-state loop's 172 ms
