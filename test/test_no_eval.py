"""Security hygiene of the package source: no code from text, YAML only through safe_load."""

from pathlib import Path
import re

import pytest

ROOT = Path(__file__).resolve().parents[1]
SOURCES = sorted((ROOT / 'invpend_ros').rglob('*.py'))
FORBIDDEN = re.compile(r'\b(eval|exec)\(|shell\s*=\s*True|os\.(system|popen)\(|'
                       r'\bpickle\b|yaml\.(load|unsafe_load|full_load)\(|__import__\(')


@pytest.mark.parametrize('path', SOURCES, ids=[str(p.relative_to(ROOT)) for p in SOURCES])
def test_no_eval_exec_shell_or_unsafe_yaml(path):
    hits = [f'{path.name}:{i}: {line.strip()}'
            for i, line in enumerate(path.read_text().splitlines(), 1)
            if FORBIDDEN.search(line)]
    assert not hits, hits
