"""pep257 docstring check of the package and its tests (ament style)."""

import pytest

try:
    from ament_pep257.main import main
except ImportError:  # pragma: no cover - ament_pep257 missing: fall back to pydocstyle
    main = None


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257():
    """Check docstrings against the pep257 convention."""
    if main is not None:
        rc = main(argv=['invpend_ros', 'test'])
        assert rc == 0, 'Found code style errors / warnings'
        return
    import subprocess
    import sys
    proc = subprocess.run([sys.executable, '-m', 'pydocstyle', '--convention=pep257',
                           'invpend_ros', 'test'], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
