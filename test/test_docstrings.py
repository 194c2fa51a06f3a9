"""Public core API has numpydoc docstrings: Parameters when it takes any, Returns when it returns.

Every public module-level function and class of the modules in :data:`COVERED` is validated
with ``numpydoc.validate`` (a class's Parameters are its constructor's, a dataclass's its
fields), and so is every public method those classes define
(:func:`test_numpydoc_sections_of_methods`).  Modules are listed explicitly; every core module
``invpend_ros/*.py`` is (:func:`test_every_core_module_is_covered`), so a new core module is added
here with its sections.
"""

import ast
import functools
import importlib
import inspect
from pathlib import Path

from numpydoc.docscrape import get_doc_object
from numpydoc.validate import validate, Validator
import pytest

ROOT = Path(__file__).resolve().parents[1] / 'invpend_ros'
#: Core modules whose public functions and classes are checked.
COVERED = ('actuation', 'analysis', 'angles', 'batch_sim', 'blas', 'campaign_setup',
           'campaign_sim', 'config', 'config_checks', 'config_model', 'delay', 'design',
           'design_margins', 'estimation', 'estimation_design', 'feedback', 'geometry',
           'integrate', 'interface', 'loop', 'loop_clock', 'model', 'model_kernel', 'model_terms',
           'monitor_view', 'node_configs',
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


def test_every_core_module_is_covered():
    core = {p.stem for p in ROOT.glob('*.py') if p.stem != '__init__'}
    assert core == set(COVERED), sorted(core ^ set(COVERED))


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


#: Class attributes that count as methods, besides plain functions.
_METHOD_KINDS = (staticmethod, classmethod, property, functools.cached_property)


def _methods(module, seen=None):
    """Dotted names of the public methods of the public classes ``module`` defines at top level.

    A method counts where a class exposes it: written in the class body, or inherited from a
    class of the same package (so a base class split off into another module is still
    checked, numpy's, filterpy's or the standard library's are not).  Properties count, also
    ``property(...)`` assigned in the body.  Each function is listed once, under the first
    class exposing it (``seen`` carries that across modules).
    """
    seen = set() if seen is None else seen
    mod = importlib.import_module(module)
    package = module.split('.')[0]
    names = []
    for node in ast.parse(Path(mod.__file__).read_text()).body:
        if not isinstance(node, ast.ClassDef) or node.name.startswith('_'):
            continue
        taken = set()
        for owner in getattr(mod, node.name).__mro__:
            for attr, obj in vars(owner).items():
                if attr in taken:
                    continue   # overridden further down the MRO
                taken.add(attr)
                if attr.startswith('_') or owner.__module__.split('.')[0] != package or \
                        not (inspect.isfunction(obj) or isinstance(obj, _METHOD_KINDS)) or \
                        (owner, attr) in seen:
                    continue
                seen.add((owner, attr))
                names.append(f'{module}.{node.name}.{attr}')
    return names


class _Validator(Validator):
    """numpydoc's validator, on an object, that also takes a ``property(lambda …)``.

    numpydoc looks for the ``def`` line of a property's getter (for its ignore comments) and
    fails with StopIteration on a lambda, which has none.
    """

    def __init__(self, obj_name):
        super().__init__(get_doc_object(obj_name))

    @property
    def source_file_def_line(self):
        try:
            return super().source_file_def_line
        except StopIteration:
            return None


def _method_errors(name):
    """Return the numpydoc errors in :data:`CHECKS` of method ``name``, validated as what it is.

    ``validate(name)`` fetches the attribute from the class, which hands a classmethod over
    bound, and numpydoc does not take a bound method for a function (no RT01): the function
    underneath a static or class method is validated instead.  A property (or cached property)
    is validated as numpydoc does, as an attribute: it needs a docstring, and Parameters (PR02)
    or a Returns section have no place in it, so RT01/RT03 do not apply.
    """
    module, cls, attr = name.rsplit('.', 2)
    obj = inspect.getattr_static(getattr(importlib.import_module(module), cls), attr)
    checks = CHECKS
    if isinstance(obj, (property, functools.cached_property)):
        checks = CHECKS - {'RT01', 'RT03'}
    elif isinstance(obj, (staticmethod, classmethod)):
        obj = obj.__func__
    return [f'{code}: {msg}' for code, msg in validate(obj, validator_cls=_Validator)['errors']
            if code in checks]


_SEEN: set = set()
METHODS = [name for module in COVERED for name in _methods(f'invpend_ros.{module}', _SEEN)]


@pytest.mark.parametrize('name', METHODS)
def test_numpydoc_sections_of_methods(name):
    errors = _method_errors(name)
    assert not errors, errors


METHOD_CASES = '''
import json


class Base:
    """A base."""

    def shift(self, k):
        """Shift by k."""
        return k

    def scale(self, k):
        """Scale by k, overridden."""
        return k


class Box(Base):
    """A box."""

    def scale(self, k):
        """Scale by k."""
        return k

    @staticmethod
    def unit(k):
        """Make a unit."""
        return k

    @classmethod
    def make(cls, k):
        """Make one."""
        return cls()

    @property
    def size(self):
        """Size in m."""
        return 1.0

    @property
    def bare(self):
        return 1.0

    length = property(lambda self: 1.0, doc="Length in m.")

    def _hidden(self, k):
        return k


class Encoder(json.JSONEncoder):
    """Only the standard library's methods."""


class _Private:
    def open(self, k):
        return k
'''


def test_the_method_check_sees_inherited_static_class_methods_and_properties(
        tmp_path, monkeypatch):
    (tmp_path / 'undocumented_cls.py').write_text(METHOD_CASES)
    monkeypatch.syspath_prepend(str(tmp_path))
    names = _methods('undocumented_cls')
    assert names == ['undocumented_cls.Base.shift', 'undocumented_cls.Base.scale'] + \
        [f'undocumented_cls.Box.{n}' for n in ('scale', 'unit', 'make', 'size', 'bare', 'length')]
    codes = {n.split('.', 1)[1]: {e.split(':')[0] for e in _method_errors(n)} for n in names}
    missing = {'PR01', 'RT01'}
    assert codes == {'Base.shift': missing, 'Base.scale': missing, 'Box.scale': missing,
                     'Box.unit': missing, 'Box.make': missing, 'Box.size': set(),
                     'Box.bare': {'GL08'}, 'Box.length': set()}
