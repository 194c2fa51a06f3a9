"""flake8 check of the package and its tests (ament style)."""

from conftest import fallback
import pytest

try:
    from ament_flake8.main import main_with_errors
except ImportError:  # pragma: no cover - ament_flake8 missing: plain flake8, never in CI
    main_with_errors = None


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8():
    """Run flake8 with the ROS 2 configuration on invpend_ros and test."""
    if main_with_errors is not None:
        rc, errors = main_with_errors(argv=['--config', 'setup.cfg', 'invpend_ros', 'test'])
        assert rc == 0, 'Found %d code style errors / warnings:\n' % len(errors) + \
            '\n'.join(errors)
        return
    fallback('ament_flake8 is not installed (plain flake8 instead)')
    import subprocess
    import sys
    proc = subprocess.run([sys.executable, '-m', 'flake8', 'invpend_ros', 'test'],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
