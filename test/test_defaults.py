"""Every parameter default is read from the schema (issue 20 §4), checked by an AST scan.

The scan covers every module under ``invpend_ros/`` except ``params/schema.py`` (which holds the
defaults).  A *parameter name* is a string constant naming a row of
:data:`invpend_ros.params.schema.PARAMETERS`.  Offenders, listed as ``file:line: source``:

* ``<receiver>.get(NAME, FALLBACK)`` unless FALLBACK is a call ``default(...)`` (or
  ``<module>.default(...)``) whose argument, when a constant, is NAME itself.  Any other
  fallback is an offender: a literal (``1.0``), but also a constant that repeats the schema
  (``ifc.REALTIME``);
* ``<receiver>.get(NAME) or ... or LITERAL``: an ``or`` chain with such a one-argument read
  that ends in a literal (``plant.get("fall_angle") or 0.0``); end it in ``default(NAME)``.

Reads the schema way pass: ``values.get(NAME, default(NAME))``, ``with_defaults(node,
values)[NAME]``, ``values.get(NAME) or default(NAME)``, a one-argument ``values.get(NAME)``
(None is "unset" and the caller decides).

Receivers.  A few mappings that are not parameters use a parameter's name for their own key:
the recorded samples by topic (``samples.get("setpoint", ())``: the setpoint topic) and the run
summary and table by column (``summary.get("force_limit") or 0.0``).  Their reads are not
parameter reads, so a call whose receiver's last name (``x`` of ``x.get``, ``self.x.get``,
``x[...].get``, ``x().get``) is in :data:`NOT_PARAMETERS` is skipped.  This is a deny list on
purpose: a parameter mapping under a new name (``cfg``, ``p``…) is still scanned; a new
non-parameter mapping that trips the scan is added here, with the reason.

Not covered: a name that is not a constant (``values.get(name, 0.0)``), whose fallback cannot
be tied to one row.
"""

from __future__ import annotations

import ast
from pathlib import Path
import textwrap

from invpend_ros.params.schema import DEFAULTS

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / 'invpend_ros'
SCHEMA = PACKAGE / 'params' / 'schema.py'

#: Receivers whose keys are not parameters although some share a parameter's name.
NOT_PARAMETERS = frozenset({
    'samples',   # recorded messages by topic name (setpoint, force…)
    'summary',   # a run's summary (setpoint, force_limit, time_mode as run)
    'table',     # a run's per-step columns (setpoint…)
    'environ',   # os.environ
})


def _last_name(node: ast.expr) -> str | None:
    """Return ``x`` of ``x``, ``a.x``, ``x[...]``, ``x(...)`` (None for anything else)."""
    while isinstance(node, (ast.Subscript, ast.Call)):
        node = node.value if isinstance(node, ast.Subscript) else node.func
    if isinstance(node, ast.Name):
        return node.id
    if isinstance(node, ast.Attribute):
        return node.attr
    return None


def _param_read(node: ast.AST) -> str | None:
    """Return the parameter name of a ``<receiver>.get(NAME, ...)`` call, else None."""
    if not (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
            and node.func.attr == 'get' and node.args and not node.keywords):
        return None
    key = node.args[0]
    if not (isinstance(key, ast.Constant) and isinstance(key.value, str)
            and key.value in DEFAULTS):
        return None
    if _last_name(node.func.value) in NOT_PARAMETERS:
        return None
    return key.value


def _is_schema_default(node: ast.expr, name: str) -> bool:
    """Whether ``node`` is ``default(...)`` / ``<module>.default(...)`` for ``name``."""
    if not (isinstance(node, ast.Call) and len(node.args) == 1 and not node.keywords):
        return False
    func = node.func
    if not ((isinstance(func, ast.Name) and func.id == 'default')
            or (isinstance(func, ast.Attribute) and func.attr == 'default')):
        return False
    arg = node.args[0]
    return not isinstance(arg, ast.Constant) or arg.value == name


def _is_literal(node: ast.expr) -> bool:
    """Whether ``node`` is a literal: a constant, ``-constant``, or a tuple/list/dict of them."""
    if isinstance(node, ast.Constant):
        return True
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
        return _is_literal(node.operand)
    if isinstance(node, (ast.Tuple, ast.List, ast.Set)):
        return all(_is_literal(e) for e in node.elts)
    if isinstance(node, ast.Dict):
        return all(k is not None and _is_literal(k) and _is_literal(v)
                   for k, v in zip(node.keys, node.values))
    return False


def offenders(source: str, label: str) -> list[str]:
    """Return ``label:line: source`` for every parameter read with a non-schema fallback."""
    tree = ast.parse(source)
    out = []
    for node in ast.walk(tree):
        name = _param_read(node)
        if name is not None and len(node.args) == 2 \
                and not _is_schema_default(node.args[1], name):
            out.append((node.lineno, ast.unparse(node)))
        if isinstance(node, ast.BoolOp) and isinstance(node.op, ast.Or):
            names = [n for n in map(_param_read, node.values[:-1]) if n is not None]
            if names and _is_literal(node.values[-1]):
                out.append((node.lineno, ast.unparse(node)))
    return [f'{label}:{line}: {text}' for line, text in sorted(set(out))]


def scan(package: Path = PACKAGE, skip: tuple[Path, ...] = (SCHEMA,)) -> list[str]:
    """Return the offenders of every module under ``package`` except ``skip``."""
    out = []
    for path in sorted(package.rglob('*.py')):
        if path in skip:
            continue
        out += offenders(path.read_text(), str(path.relative_to(package.parent)))
    return out


def test_every_parameter_default_comes_from_the_schema():
    """No module reads a parameter with a literal (or otherwise non-schema) fallback."""
    found = scan()
    assert not found, ('parameter defaults not read from params/schema.py (use default(NAME) '
                       'or with_defaults(node, values)[NAME]):\n' + '\n'.join(found))


def test_the_scan_catches_planted_offenders(tmp_path):
    """Planted literal fallbacks are listed as file:line; the schema ways and non-params pass."""
    pkg = tmp_path / 'invpend_ros'
    (pkg / 'params').mkdir(parents=True)
    (pkg / 'params' / 'schema.py').write_text('x = values.get("setpoint", 0.0)\n')
    (pkg / 'planted.py').write_text(textwrap.dedent('''\
        from invpend_ros import interface as ifc
        from invpend_ros.params import schema
        from invpend_ros.params.schema import default, with_defaults
        a = params.get("actuator_gain", 1.0)
        b = float(plant.get("fall_angle", 0.0) or 0.0)
        c = plant.get("time_mode", ifc.REALTIME)
        d = self.values["plant"].get("setpoint", default("force_limit"))
        e = ctrl.get("force_limit") or plant.get("force_limit") or 0.0
        f = params.get("Q", [])
        g = params.get("control_rate", default("control_rate"))
        h = params.get("seed", schema.default("seed"))
        i = with_defaults("plant", params)["fall_angle"]
        j = float(ctrl.get("setpoint") or default("setpoint"))
        k = params.get("measured")
        m = samples.get("setpoint", ())
        n = float(summary.get("force_limit") or 0.0) or None
        o = params.get("not_a_parameter", 1.0)
        q = params.get(name, 1.0)
        '''))
    found = scan(pkg, skip=(pkg / 'params' / 'schema.py',))
    lines = [int(f.split(':')[1]) for f in found]
    assert lines == [4, 5, 5, 6, 7, 8, 9], found
    assert found[0] == 'invpend_ros/planted.py:4: params.get(\'actuator_gain\', 1.0)'
