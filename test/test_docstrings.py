"""Public core API has numpydoc docstrings: Parameters when it takes any, Returns when it returns.

Every public module-level function and class of the modules in :data:`COVERED` is validated
with ``numpydoc.validate`` (a class's Parameters are its constructor's, a dataclass's its
fields).  Modules are listed explicitly; every core module ``invpend_ros/*.py`` is, so a new
core module is added here with its sections.  Public methods are not checked yet.
"""

import ast
import importlib
from pathlib import Path

from numpydoc.validate import validate
import pytest

ROOT = Path(__file__).resolve().parents[1] / 'invpend_ros'
#: Core modules whose public functions and classes are checked.
COVERED = ('actuation', 'analysis', 'angles', 'batch_sim', 'blas', 'campaign_setup',
           'campaign_sim', 'config', 'config_checks', 'config_model', 'delay', 'design',
           'design_margins', 'estimation', 'feedback', 'geometry', 'integrate', 'interface',
           'loop', 'loop_clock', 'model', 'model_kernel', 'monitor_view', 'node_configs',
           'paramfile', 'params', 'roa', 'simulation', 'stats', 'swingup', 'swingup_catch',
           'truth', 'urdf', 'variation')
#: numpydoc checks required: a docstring, every parameter documented (and none unknown) with a
#: description, a Returns section with a description when the function returns a value.
CHECKS = {'GL08', 'PR01', 'PR02', 'PR07', 'RT01', 'RT03'}


def _public(module):
    """Dotted names of the public functions and classes ``module`` defines at top level."""
    tree = ast.parse((ROOT / f'{module}.py').read_text())
    return [f'invpend_ros.{module}.{n.name}' for n in tree.body
            if isinstance(n, (ast.FunctionDef, ast.ClassDef)) and not n.name.startswith('_')]


ITEMS = [name for module in COVERED for name in _public(module)]


def test_every_covered_module_is_a_core_module_with_public_items():
    for module in COVERED:
        assert (ROOT / f'{module}.py').is_file(), module
        assert _public(module), module
        importlib.import_module(f'invpend_ros.{module}')


@pytest.mark.parametrize('name', ITEMS)
def test_numpydoc_sections(name):
    errors = [f'{code}: {msg}' for code, msg in validate(name)['errors'] if code in CHECKS]
    assert not errors, errors


def test_the_check_finds_a_missing_section(tmp_path, monkeypatch):
    (tmp_path / 'undocumented_mod.py').write_text(
        'def scale(x, k):\n    """Scale x by k."""\n    return k * x\n')
    monkeypatch.syspath_prepend(str(tmp_path))
    codes = {code for code, _ in validate('undocumented_mod.scale')['errors']}
    assert {'PR01', 'RT01'} <= codes
