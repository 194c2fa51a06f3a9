"""pep257 docstring check of the package and its tests (ament style)."""

from conftest import fallback
import pytest

try:
    from ament_pep257.main import main
except ImportError:  # pragma: no cover - ament_pep257 missing: pydocstyle, never in CI
    main = None

# The pep257 convention (which leaves D203/D212/D213 alone, so a multi-line summary may start
# on the first or the second line) minus missing-docstring and 'This' checks, as ament does.
IGNORE = ['D100', 'D101', 'D102', 'D103', 'D104', 'D105', 'D106', 'D107', 'D404']


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257():
    """Check docstrings against the pep257 convention."""
    if main is not None:
        rc = main(argv=['--convention', 'pep257', '--add-ignore', *IGNORE, '--',
                        'invpend_ros', 'test'])
        assert rc == 0, 'Found code style errors / warnings'
        return
    fallback('ament_pep257 is not installed (pydocstyle instead)')
    import subprocess
    import sys
    proc = subprocess.run([sys.executable, '-m', 'pydocstyle', '--convention=pep257',
                           '--add-ignore=' + ','.join(IGNORE), 'invpend_ros', 'test'],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
