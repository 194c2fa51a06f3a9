"""ROS-free public API has numpydoc sections: Parameters when it takes any, Returns if it returns.

Every public module-level function and class of the modules in :data:`COVERED` is validated
with ``numpydoc.validate`` (a class's Parameters are its constructor's, a dataclass's its
fields), and so is every public method those classes define
(:func:`test_numpydoc_sections_of_methods`).  The modules are discovered, not listed: every
module of the ROS-free packages of ``invpend_ros`` (all but :data:`ROS_PACKAGES`, the same split
as ``.importlinter``), walked with :mod:`pkgutil`, so a new module is checked from the start.
A ``typing.Protocol`` class is not checked for constructor parameters (it is never built).
"""

import ast
import functools
import importlib
import inspect
from pathlib import Path
import pkgutil

from numpydoc.docscrape import get_doc_object
from numpydoc.validate import validate, Validator
import pytest

ROOT = Path(__file__).resolve().parents[1] / 'invpend_ros'
#: The subpackages of invpend_ros that run with ROS: their modules are not covered here.
ROS_PACKAGES = ('nodes', 'tools', 'dashboard', 'bench')
#: numpydoc checks required: a docstring, every parameter documented (and none unknown) with a
#: description, a Returns section with a description when the function returns a value.
CHECKS = {'GL08', 'PR01', 'PR02', 'PR07', 'RT01', 'RT03'}


def _discover():
    """Names (relative to invpend_ros) of the ROS-free modules, packages' ``__init__`` included.

    Returns
    -------
    tuple of str
        The top-level modules and every module, at any depth, of the packages not in
        :data:`ROS_PACKAGES`, sorted.
    """
    names = []
    for info in pkgutil.iter_modules([str(ROOT)]):
        if info.name in ROS_PACKAGES:
            continue
        names.append(info.name)
        if info.ispkg:
            names += [f'{info.name}.{sub.name}' for sub in
                      pkgutil.walk_packages([str(ROOT / info.name)], onerror=_raise)]
    return tuple(sorted(names))


def _raise(name):
    """Make :func:`pkgutil.walk_packages` fail on a package that does not import."""
    raise ImportError(name)


#: Every ROS-free module (relative to invpend_ros).
COVERED = _discover()
#: ROS-free modules whose public functions, classes and methods are checked.


def _path(module):
    """Return the source file of ``module`` (relative to invpend_ros)."""
    path = ROOT.joinpath(*module.split('.'))
    return path / '__init__.py' if path.is_dir() else path.with_suffix('.py')


def _public(module):
    """Dotted names of the public functions and classes ``module`` defines at top level."""
    tree = ast.parse(_path(module).read_text())
    return [f'invpend_ros.{module}.{n.name}' for n in tree.body
            if isinstance(n, (ast.FunctionDef, ast.ClassDef)) and not n.name.startswith('_')]


ITEMS = [name for module in COVERED for name in _public(module)]


def test_discovery_finds_every_ros_free_module():
    """The pkgutil walk and the files agree, and it leaves out exactly the ROS packages."""
    files = {'.'.join(p.relative_to(ROOT).with_suffix('').parts).removesuffix('.__init__')
             for p in ROOT.rglob('*.py') if p.relative_to(ROOT).parts[0] not in ROS_PACKAGES}
    files.discard('__init__')
    assert set(_discover()) == files, sorted(set(_discover()) ^ files)
    assert {'interface', 'blas', 'physics.model', 'params.settings', 'design.lqr',
            'laws.feedback', 'estimation.filters', 'plant.simulation', 'analysis.stats',
            'assembly.designed_loop'} <= set(COVERED)
    assert all((ROOT / p).is_dir() for p in ROS_PACKAGES)
    assert not [m for m in COVERED if m.split('.')[0] in ROS_PACKAGES]


def test_every_covered_module_is_a_ros_free_module_with_public_items():
    """Each covered module imports; each that is not a package's ``__init__`` has public items."""
    for module in COVERED:
        assert _path(module).is_file(), module
        importlib.import_module(f'invpend_ros.{module}')
        assert _public(module) or _path(module).name == '__init__.py', module


def _is_protocol(name):
    """Whether ``name`` is a ``typing.Protocol`` class (never instantiated: no constructor)."""
    module, _, attr = name.rpartition('.')
    obj = getattr(importlib.import_module(module), attr)
    return isinstance(obj, type) and getattr(obj, '_is_protocol', False)


@pytest.mark.parametrize('name', ITEMS)
def test_numpydoc_sections(name):
    """Every check of CHECKS; a Protocol's constructor parameters (``*args``) are not its own."""
    skip = {'PR01', 'PR02'} if _is_protocol(name) else set()
    errors = [f'{code}: {msg}' for code, msg in validate(name)['errors']
              if code in CHECKS - skip]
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
