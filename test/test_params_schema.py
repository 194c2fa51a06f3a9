"""The parameter schema is the one list: the docs' tables and the nodes' defaults follow it."""

from pathlib import Path
import re

import pytest

from invpend_ros.params import settings as config
from invpend_ros.params import settings as config_model
from invpend_ros.params import schema as params
from invpend_ros.laws import swingup
from invpend_ros.params.schema import LOOP_NODES, PARAMETERS

ROOT = Path(__file__).resolve().parents[1]


def _schema_rows():
    """(node, name, live) for every parameter a node declares."""
    return {(node, p.name, p.live) for p in PARAMETERS for node in p.nodes}


def test_interface_md_holds_the_generated_table():
    text = (ROOT / 'docs' / 'interface.md').read_text()
    match = re.search(r'<!-- params:begin -->\n(.*?)<!-- params:end -->', text, re.S)
    assert match, 'docs/interface.md: no <!-- params:begin/end --> block'
    assert match.group(1) == params.markdown_table()


def _readme_rows():
    text = (ROOT / 'README.md').read_text()
    lines = text[text.index('| where | name | meaning | live |'):].splitlines()[2:]
    rows = set()
    for line in lines:
        if not line.startswith('|'):
            break
        where, names, _meaning, live = [c.strip() for c in line.strip('|').split(' | ')]
        nodes = LOOP_NODES if where == '`/**`' else (where.strip('`'),)
        for name in re.findall(r'`([^`]+)`', names):
            rows |= {(node, name, live != 'no') for node in nodes}
    return rows


def test_readme_table_lists_exactly_the_schema():
    readme, schema = _readme_rows(), _schema_rows()
    assert readme - schema == set(), 'in README.md, not in params.py (or live differs)'
    assert schema - readme == set(), 'in params.py, not in README.md (or live differs)'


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
