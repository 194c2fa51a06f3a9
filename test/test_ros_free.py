"""The ROS-free core imports no ROS: every module of the ``ros-free`` contract's packages.

The packages are read from ``.importlinter`` and their modules discovered with pkgutil (no
list by hand), each imported from the source tree in a fresh interpreter; a few ROS-free
modules of the ROS packages (the urdf tool, the Foxglove view) too.
"""

import configparser
from pathlib import Path
import pkgutil
import subprocess
import sys

ROS_PREFIXES = ("rclpy", "rcl_", "sensor_msgs", "std_msgs", "geometry_msgs", "diagnostic_msgs",
                "rosgraph_msgs", "builtin_interfaces")
REPO = Path(__file__).resolve().parents[1]


def _ros_free_sources():
    """Return the packages and modules of the ``ros-free`` contract of ``.importlinter``."""
    cfg = configparser.ConfigParser()
    cfg.read(REPO / ".importlinter")
    value = cfg["importlinter:contract:ros-free"]["source_modules"]
    return [line.strip() for line in value.splitlines() if line.strip()]


#: The ROS-free children of invpend_ros (the contract's); the others run with ROS.
ROS_FREE = _ros_free_sources()


def _ros_free_modules():
    """Dotted names of every ROS-free module of invpend_ros, discovered with pkgutil."""
    names = []
    for info in pkgutil.iter_modules([str(REPO / "invpend_ros")], "invpend_ros."):
        if info.name not in ROS_FREE:
            continue
        names.append(info.name)
        if info.ispkg:
            path = REPO.joinpath(*info.name.split("."))
            names += [m.name for m in pkgutil.walk_packages([str(path)], info.name + ".")]
    return sorted(names)


CORE = _ros_free_modules()


def test_core_imports_no_rclpy():
    """Every ROS-free module imports without ROS (checked after each import and at the end)."""
    code = ("import importlib, sys\n"
            f"for name in {CORE!r}:\n"
            "    module = importlib.import_module(name)\n"
            f"    if not module.__file__.startswith({str(REPO / 'invpend_ros')!r}):\n"
            "        sys.exit(f'{name} imported from {module.__file__}, not the source tree')\n"
            f"    bad = [m for m in sys.modules if m.startswith({ROS_PREFIXES!r})]\n"
            "    if bad:\n"
            "        sys.exit(f'{name} imports {bad}')\n"
            "assert 'rclpy' not in sys.modules\n")
    result = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True,
                            text=True, timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr


def test_core_list_is_complete():
    """The walk finds every module of the ROS-free packages, and none of the ROS ones."""
    def child(path):
        return "invpend_ros." + path.relative_to(REPO / "invpend_ros").with_suffix("").parts[0]
    files = {".".join(p.relative_to(REPO).with_suffix("").parts).removesuffix(".__init__")
             for p in (REPO / "invpend_ros").rglob("*.py") if child(p) in ROS_FREE}
    assert set(CORE) == files, sorted(set(CORE) ^ files)
    assert {"invpend_ros.interface", "invpend_ros.blas", "invpend_ros.physics.model",
            "invpend_ros.params.settings", "invpend_ros.params.files", "invpend_ros.design.lqr",
            "invpend_ros.laws.swingup", "invpend_ros.estimation.filters",
            "invpend_ros.plant.clock", "invpend_ros.plant.simulation",
            "invpend_ros.analysis.run_metrics", "invpend_ros.assembly.designed_loop"} <= set(CORE)
    ros = {child(p) for p in (REPO / "invpend_ros").glob("*/__init__.py")} - set(ROS_FREE)
    assert {"invpend_ros.nodes", "invpend_ros.tools"} <= ros and not ros & set(CORE), ros


def test_shared_core_helpers_import_no_rclpy():
    """stats, angles and paramfile stay ROS-free."""
    code = ("import sys; import invpend_ros.analysis.stats, invpend_ros.physics.angles, "
            "invpend_ros.params.files; "
            "bad = [m for m in sys.modules if m.startswith(('rclpy', 'rcl_', 'sensor_msgs'))]; "
            "print(bad); sys.exit(1 if bad else 0)")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            cwd=REPO)
    assert result.returncode == 0, result.stdout + result.stderr


def test_new_core_and_view_modules_import_no_rclpy():
    """geometry, urdf, the urdf tool and the Foxglove view load no rclpy / ROS messages."""
    code = ('import sys; import invpend_ros.physics.geometry, invpend_ros.physics.description, '
            'invpend_ros.tools.urdf, '
            'invpend_ros.nodes.viewers.foxglove_view, invpend_ros.nodes.viewers.foxglove_layout; '
            "bad = [m for m in sys.modules if m.startswith(('rclpy', 'rcl_', 'sensor_msgs', "
            "'visualization_msgs'))]; print(bad); sys.exit(1 if bad else 0)")
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                            cwd=REPO, timeout=60)
    assert result.returncode == 0, result.stdout + result.stderr
