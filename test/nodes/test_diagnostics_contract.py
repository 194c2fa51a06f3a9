"""Diagnostics contract: every key read in invpend_ros/ is one that its producer writes.

Statically, every module of invpend_ros/ except ``interface.py`` and the producers (the node
modules that write the ``<node>: loop`` statuses) is scanned:

* **Keys are read through interface constants.**  A string literal that names a diagnostics
  key, read from a mapping (``values["failure"]``, ``plant.get("latency_max_us")``,
  ``"step" in pv``), fails — unless it is also a parameter name (a parameter read) or a key
  that a non-producer module writes into a dict literal of its own (a summary or benchmark
  row reusing the name, e.g. the harness summary's ``steps``).
* **Every constant read belongs to its producer.**  Each ``ifc.NAME`` (or
  ``from invpend_ros.interface import NAME``) that names a diagnostics key counts as a read;
  where the expression names its node (``plant``/``pv``, ``controller``/``ctrl``,
  ``estimator``), the key must be in that node's tuple of
  :data:`invpend_ros.interface.DIAGNOSTICS_KEYS`, else in one of them.
* **No read of a key nobody writes:** a literal read from a mapping named like a node that is
  neither a key, nor a parameter of that node, nor a tool's own key fails.

Live, one lockstep run checks that every node publishes exactly its tuple.
"""

import ast
from pathlib import Path
import re
import signal

from invpend_ros import interface as ifc
from invpend_ros.nodes.viewers.monitor_view import WATCH_KEYS
from invpend_ros.params.schema import PARAMETERS
import pytest

from support.nodes import CONFIG, lockstep_layer

ROOT = Path(__file__).resolve().parents[2] / 'invpend_ros'
#: Modules that write the statuses (their counters are plain dicts keyed by the names).
PRODUCERS = ('interface.py', 'nodes/plant.py', 'nodes/plant_io/counters.py',
             'nodes/estimator.py', 'nodes/controller.py', 'nodes/ros/diagnostics.py')
#: Consumers the scan must find constant reads in (proof that it sees them).
KNOWN_CONSUMERS = ('nodes/viewers/monitor_view.py', 'tools/harness_parts/evaluate.py',
                   'bench/loops.py', 'dashboard/node.py', 'nodes/viewers/foxglove_feed.py')
PRODUCER_HINTS = (('plant', r'plant|\bpv\b'), ('controller', r'controller|\bctrl\b'),
                  ('estimator', r'estimator'))
WRITTEN = set().union(*ifc.DIAGNOSTICS_KEYS.values())
#: Parameter names (a read of one is a parameter read).
PARAMETER_NAMES = {p.name for p in PARAMETERS}
#: Interface constants that name a diagnostics key (not a topic, time mode or frame).
NOT_KEYS = set(ifc.TOPICS) | set(ifc.TIME_MODES) | {ifc.FORCE_FRAME}
KEY_CONSTANTS = {n for n in dir(ifc) if n.isupper() and isinstance(getattr(ifc, n), str)
                 and getattr(ifc, n) not in NOT_KEYS}


def _modules():
    """Every scanned module: ``(path relative to invpend_ros/, syntax tree)``."""
    for path in sorted(ROOT.rglob('*.py')):
        rel = path.relative_to(ROOT).as_posix()
        if rel not in PRODUCERS:
            yield rel, ast.parse(path.read_text())


def _producer(text):
    for node, pattern in PRODUCER_HINTS:
        if re.search(pattern, text):
            return node
    return None


def _aliases(tree):
    """Names that stand for the interface module, and names imported from it."""
    modules, names = set(), {}
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module == 'invpend_ros':
            modules |= {a.asname or a.name for a in node.names if a.name == 'interface'}
        elif isinstance(node, ast.ImportFrom) and node.module == 'invpend_ros.interface':
            names.update({a.asname or a.name: a.name for a in node.names})
        elif isinstance(node, ast.Import):
            modules |= {a.asname for a in node.names
                        if a.name == 'invpend_ros.interface' and a.asname}
    return modules, names


def _constant(node, aliases):
    """Return the interface constant ``node`` names (``ifc.FAILURE``, ``FAILURE``), or None."""
    modules, names = aliases
    if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) \
            and node.value.id in modules:
        return node.attr
    if isinstance(node, ast.Name) and node.id in names:
        return names[node.id]
    return None


def _read_key(node):
    """Return ``(receiver, key expression)`` if ``node`` reads a key from a mapping."""
    if isinstance(node, ast.Subscript) and isinstance(node.ctx, ast.Load):
        return node.value, node.slice
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) \
            and node.func.attr in ('get', 'pop') and node.args:
        return node.func.value, node.args[0]
    if isinstance(node, ast.Compare) and len(node.ops) == 1 \
            and isinstance(node.ops[0], (ast.In, ast.NotIn)):
        return node.comparators[0], node.left
    return None


def _walk(tree):
    """Yield ``(node, parent, function words)``: the innermost function's name and arguments."""
    def visit(node, parent, words):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            words = ' '.join([node.name] + [a.arg for a in node.args.args])
        yield node, parent, words
        for child in ast.iter_child_nodes(node):
            yield from visit(child, node, words)
    yield from visit(tree, None, '')


def _own_keys():
    """Keys that the scanned modules write into dict literals of their own (rows, summaries)."""
    return {k.value for _, tree in _modules() for d in ast.walk(tree) if isinstance(d, ast.Dict)
            for k in d.keys if isinstance(k, ast.Constant) and isinstance(k.value, str)}


def scan(modules):
    """Return ``(constant reads, literal reads)`` of ``[(name, tree)]``.

    A constant read is ``(module, producer or None, key, line)``; a literal read that breaks
    the contract is ``(module, key, line, why)``.
    """
    own = _own_keys()
    constants, literals = [], []
    for rel, tree in modules:
        aliases = _aliases(tree)
        for node, parent, words in _walk(tree):
            name = _constant(node, aliases)
            if name in KEY_CONSTANTS:
                near = ast.unparse(parent) if isinstance(
                    parent, (ast.Call, ast.Subscript, ast.Compare)) else ''
                constants.append((rel, _producer(near) or _producer(words), getattr(ifc, name),
                                  node.lineno))
            read = _read_key(node)
            if read is None or not isinstance(read[1], ast.Constant) \
                    or not isinstance(read[1].value, str):
                continue
            receiver = ast.unparse(read[0])
            if 'param' in receiver:
                continue        # a parameter dict (``params["plant"].get("actuation")``)
            key, producer = read[1].value, _producer(f'{receiver} {words}')
            if key in WRITTEN and key not in PARAMETER_NAMES and (producer or key not in own):
                literals.append((rel, key, node.lineno, 'a key spelled, not ifc.<NAME>'))
            elif producer and key not in WRITTEN | PARAMETER_NAMES | own:
                literals.append((rel, key, node.lineno, f'{producer} writes no such key'))
    return constants, literals


def test_consumers_read_keys_through_constants():
    """No module outside the producers and interface.py spells a diagnostics key."""
    _, literals = scan(_modules())
    assert not literals, f'(module, key, line, why): {literals}'


def test_every_constant_read_is_written_by_its_producer():
    constants, _ = scan(_modules())
    assert set(KNOWN_CONSUMERS) <= {c[0] for c in constants}   # the scan sees each of them
    wrong = [c for c in constants if c[2] not in (ifc.DIAGNOSTICS_KEYS[c[1]] if c[1] else
                                                  WRITTEN)]
    assert not wrong, f'read but not written (module, producer, key, line): {wrong}'


def _scan_text(tmp_path, text):
    path = tmp_path / 'view.py'
    path.write_text(text)
    return scan([('view.py', ast.parse(path.read_text()))])


def test_the_scan_finds_a_key_nobody_writes(tmp_path):
    _, literals = _scan_text(tmp_path, 'def at_limit(force, controller):\n'
                                       '    values = controller.values if controller else {}\n'
                                       '    return values.get("at_limit", "")\n')
    assert literals == [('view.py', 'at_limit', 3, 'controller writes no such key')]


def test_the_scan_finds_a_spelled_key_and_a_misattributed_constant(tmp_path):
    constants, literals = _scan_text(
        tmp_path, 'from invpend_ros import interface as face\n'
                  'from invpend_ros.interface import WATCHDOG_ACTIVE as W\n'
                  'def show(values, ctrl):\n'
                  '    return values["failure"], ctrl.get(W), ctrl.get(face.STEP)\n')
    assert literals == [('view.py', 'failure', 4, 'a key spelled, not ifc.<NAME>')]
    assert constants == [('view.py', 'controller', ifc.WATCHDOG_ACTIVE, 4),
                         ('view.py', 'controller', ifc.STEP, 4)]
    assert ifc.WATCHDOG_ACTIVE not in ifc.CONTROLLER_KEYS   # so the test above would fail


def test_named_keys_are_written():
    """The monitor lists plant keys; every key constant of the interface is written."""
    assert set(WATCH_KEYS) <= set(ifc.PLANT_KEYS)
    named = {getattr(ifc, n) for n in KEY_CONSTANTS}
    assert named <= WRITTEN, named - WRITTEN


@pytest.mark.ros
def test_every_node_publishes_exactly_its_keys(tmp_path, start_loop):
    run = start_loop([CONFIG / 'single.yaml', lockstep_layer(tmp_path)], 'lockstep')
    run.wait_started()
    for node in ifc.DIAGNOSTICS_KEYS:
        assert run.wait_diag(node, lambda *e: True, timeout=15.0, after=0.0), node
    codes = run.stop(signal.SIGINT)
    for node, keys in ifc.DIAGNOSTICS_KEYS.items():
        assert list(run.diag[node][2]) == list(keys), node
    assert all(code == 0 for code, _ in codes.values()), codes
