"""The parameter schema is the one list: the docs' one table and the nodes' defaults follow it."""

from pathlib import Path
import re

import pytest

from invpend_ros.params import settings as config
from invpend_ros.params import settings as config_model
from invpend_ros.params import schema as params
from invpend_ros.laws import swingup
from invpend_ros.params.schema import LOOP_NODES, PARAMETERS

ROOT = Path(__file__).resolve().parents[2]


def _schema_rows():
    """(node, name, live) for every parameter a node declares."""
    return {(node, p.name, p.live) for p in PARAMETERS for node in p.nodes}


def test_interface_md_holds_the_generated_table():
    text = (ROOT / 'docs' / 'interface.md').read_text()
    match = re.search(r'<!-- params:begin -->\n(.*?)<!-- params:end -->', text, re.S)
    assert match, 'docs/interface.md: no <!-- params:begin/end --> block'
    assert match.group(1) == params.markdown_table()


def _interface_rows():
    """(node, name, live) for every row of the generated table in docs/interface.md."""
    text = (ROOT / 'docs' / 'interface.md').read_text()
    block = re.search(r'<!-- params:begin -->\n(.*?)<!-- params:end -->', text, re.S).group(1)
    rows = set()
    for line in block.splitlines()[2:]:
        node, name, _type, _default, _unit, live, _text = \
            [c.strip() for c in re.split(r'(?<!\\)\|', line.strip().strip('|'))]
        nodes = LOOP_NODES if node == '/**' else tuple(n.strip() for n in node.split(','))
        rows |= {(n, name.strip('`'), live != 'no') for n in nodes}
    return rows


def test_interface_table_lists_exactly_the_schema():
    table, schema = _interface_rows(), _schema_rows()
    assert table - schema == set(), 'in docs/interface.md, not in the schema (or live differs)'
    assert schema - table == set(), 'in the schema, not in docs/interface.md (or live differs)'


def _table_headers(text):
    """Header cells of every markdown table in ``text`` (a row followed by a |---| row)."""
    lines = text.splitlines()
    return [[c.strip() for c in line.strip().strip('|').split('|')]
            for line, below in zip(lines, lines[1:])
            if line.lstrip().startswith('|') and re.match(r'^\s*\|[\s:|-]+\|\s*$', below)]


def test_readme_links_to_the_one_parameter_table():
    """The README holds no parameter table; it links to the generated one in docs/interface.md."""
    readme = (ROOT / 'README.md').read_text()
    for header in _table_headers(readme):
        cells = {c.strip('`').lower() for c in header}
        assert not cells & {'name', 'live', 'default'}, \
            f'README.md: a parameter table {header}; it belongs in docs/interface.md only'
    rows = [line for line in readme.splitlines() if line.lstrip().startswith('|')]
    named = {p.name for p in PARAMETERS if any(f'| `{p.name}` |' in row for row in rows)}
    assert not named, f'README.md: table rows for the parameters {sorted(named)}'
    assert 'docs/interface.md#parameters' in readme, \
        'README.md: no link to the parameter table (docs/interface.md#parameters)'
    interface = (ROOT / 'docs' / 'interface.md').read_text()
    assert re.search(r'^## Parameters$', interface, re.M), 'docs/interface.md: no "## Parameters"'


def test_one_row_per_name_and_node():
    seen = [(node, p.name) for p in PARAMETERS for node in p.nodes]
    assert len(seen) == len(set(seen))


def test_core_defaults_come_from_the_schema():
    timing = config.timing_from_params({})
    assert timing.control_rate == params.default('control_rate')
    assert timing.time_mode == params.default('time_mode')
    s = swingup.SwingUpSettings()
    for name in s.__dataclass_fields__:
        assert getattr(s, name) == params.default(f'swingup_{name}'), name
    assert config.controller_from_params(config_model.model_from_params({}), {}).integral == \
        params.default('integral')


def test_a_bad_row_fails_at_once():
    with pytest.raises(ValueError, match='unknown type'):
        params.Param('x', 'double', 1.0, '', True, ('plant',), 'x')
    with pytest.raises(ValueError, match='unknown nodes'):
        params.Param('x', 'float', 1.0, '', True, ('harness',), 'x')
    with pytest.raises(ValueError, match='can be unset'):
        params.Param('x', 'str', None, '', True, ('plant',), 'x')
