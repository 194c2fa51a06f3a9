"""Check that the package is a valid ament_python package and installs its console scripts."""

import ast
import configparser
import io
import os
from pathlib import Path
import shutil
import subprocess
import tokenize

from conftest import require, require_import
import pytest

ROOT = Path(__file__).resolve().parents[1]


def _console_scripts():
    """Return the console script names declared in setup.py."""
    import ast
    tree = ast.parse((ROOT / 'setup.py').read_text())
    names = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and \
                ' = invpend_ros.' in node.value:
            names.append(node.value.split('=')[0].strip())
    return names


def test_colcon_list_reports_ament_python():
    """`colcon list` identifies the repository root as an ament_python package."""
    colcon = shutil.which('colcon')
    require(colcon is not None, 'colcon is not installed (run scripts/setup.sh)')
    proc = subprocess.run([colcon, '--log-base', os.devnull, 'list', '--base-paths', str(ROOT)],
                          cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    lines = [line.split() for line in proc.stdout.splitlines() if line.strip()]
    assert ['invpend_ros', '.', '(ros.ament_python)'] in lines or \
        ['invpend_ros', str(ROOT), '(ros.ament_python)'] in lines, proc.stdout


def test_console_scripts_installed():
    """Every declared console script is installed into lib/invpend_ros of the install prefix."""
    ament_index_python = require_import('ament_index_python')
    try:
        prefix = Path(ament_index_python.get_package_prefix('invpend_ros'))
    except ament_index_python.PackageNotFoundError:
        pytest.fail('invpend_ros not found in AMENT_PREFIX_PATH=%r (source scripts/env.sh)'
                    % os.environ.get('AMENT_PREFIX_PATH'))
    lib = prefix / 'lib' / 'invpend_ros'
    names = _console_scripts()
    assert len(names) == 13, names
    missing = [n for n in names if not (lib / n).is_file()]
    assert not missing, 'missing in %s: %s' % (lib, missing)
    share = Path(ament_index_python.get_package_share_directory('invpend_ros'))
    assert (share / 'package.xml').is_file()


def test_setup_cfg_script_dirs():
    """setup.cfg routes scripts to lib/<package>, as ros2 run expects."""
    cfg = configparser.RawConfigParser()
    cfg.read(ROOT / 'setup.cfg')
    assert cfg.get('develop', 'script_dir') == '$base/lib/invpend_ros'
    assert cfg.get('install', 'install_scripts') == '$base/lib/invpend_ros'


def test_console_entry_makes_blas_single_threaded_unless_chosen():
    """Set before numpy loads: BLAS threads livelock under SCHED_FIFO (entry.py)."""
    from invpend_ros.nodes.start import BLAS_THREAD_VARIABLES, single_thread_blas
    env = {'OMP_NUM_THREADS': '4'}
    single_thread_blas(env)
    assert env == {**dict.fromkeys(BLAS_THREAD_VARIABLES, '1'), 'OMP_NUM_THREADS': '4'}


#: Most code lines one module may have (docs/architecture.md: one idea per module, issue 11).
#: Biggest today: bench/floor.py, 239 code lines.
MAX_CODE_LINES = 300
#: The node shells stay thin: their logic lives in the ROS-free packages.  Biggest today:
#: nodes/plant.py, 161 code lines.
MAX_NODE_CODE_LINES = 200
NODES = ('plant', 'estimator', 'controller', 'monitor')
#: Most modules directly in invpend_ros/ (besides __init__.py): the rest are in subpackages.
MAX_TOP_MODULES = 8
_NOT_CODE = {tokenize.COMMENT, tokenize.NL, tokenize.NEWLINE, tokenize.INDENT, tokenize.DEDENT,
             tokenize.ENDMARKER, tokenize.ENCODING}


def code_lines(text):
    """Count the lines of ``text`` that hold code: blank lines, comments and docstrings are out.

    A docstring is any statement that is a string literal alone (module, class and function
    docstrings, and attribute docstrings after an assignment).  A line counts when a token
    other than a comment, a newline or an indent lies on it (a multi-line token counts each of
    its lines).

    Parameters
    ----------
    text : str
        Python source.

    Returns
    -------
    int
        The number of code lines.
    """
    docs = set()
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant) and \
                isinstance(node.value.value, str):
            docs.update(range(node.lineno, node.end_lineno + 1))
    lines = set()
    for tok in tokenize.generate_tokens(io.StringIO(text).readline):
        if tok.type not in _NOT_CODE:
            lines.update(range(tok.start[0], tok.end[0] + 1))
    return len(lines - docs)


def _code_sizes():
    """Map each module of invpend_ros (path from the repository) to its code lines."""
    return {str(p.relative_to(ROOT)): code_lines(p.read_text())
            for p in sorted((ROOT / 'invpend_ros').rglob('*.py'))}


def test_code_lines_counts_code_only():
    text = ('"""Module doc.\n\nMore.\n"""\n\n# a comment\nimport os\n\n\n'
            'def f(x):\n    """Doc."""\n    # note\n    y = """a\nb"""\n    return (x +\n'
            '            y)  # trailing\n\n\nZ = 1\n"""Attribute doc."""\n')
    assert code_lines(text) == 7   # import, def, y = (2 lines), return (2 lines), Z


def test_no_module_over_max_code_lines():
    """docs/architecture.md: one idea per module, none over MAX_CODE_LINES code lines."""
    sizes = _code_sizes()
    assert len(sizes) > 50, sizes
    over = {p: n for p, n in sizes.items() if n > MAX_CODE_LINES}
    assert not over, over


def test_node_modules_stay_short():
    """The plant, estimator, controller and monitor nodes are thin shells around the core."""
    sizes = {n: code_lines((ROOT / 'invpend_ros' / 'nodes' / f'{n}.py').read_text())
             for n in NODES}
    assert not {n: k for n, k in sizes.items() if k > MAX_NODE_CODE_LINES}, sizes


def test_module_file_names_are_unique():
    """No two modules share a file name (__init__.py, __main__.py aside): a name says where."""
    where = {}
    for path in sorted((ROOT / 'invpend_ros').rglob('*.py')):
        if path.name not in ('__init__.py', '__main__.py'):
            where.setdefault(path.name, []).append(str(path.relative_to(ROOT)))
    assert not {n: ps for n, ps in where.items() if len(ps) > 1}, \
        {n: ps for n, ps in where.items() if len(ps) > 1}


def test_few_modules_at_the_top_of_the_package():
    top = sorted(p.name for p in (ROOT / 'invpend_ros').glob('*.py')
                 if p.name not in ('__init__.py', '__main__.py'))
    assert top and len(top) <= MAX_TOP_MODULES, top
