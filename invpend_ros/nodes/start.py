"""Console entry points of the nodes: the signal watcher first, then the node's module.

The node modules import numpy, scipy and python-control (a second or more); installing
:mod:`invpend_ros.nodes.ros.shutdown` before that makes a Ctrl-C during start-up a clean, quiet
exit.  BLAS is also limited to one thread before numpy loads it
(:func:`invpend_ros.blas.single_thread_blas`).
``python -m invpend_ros.nodes.start <node> [args]`` runs the same path as
``ros2 run invpend_ros <node> [args]``.
"""

from __future__ import annotations

import importlib
import os
import sys

from invpend_ros.blas import BLAS_THREAD_VARIABLES, single_thread_blas  # noqa: F401
from invpend_ros.nodes.ros.shutdown import install

NODES = ("plant", "estimator", "controller", "monitor", "loop")


def prepare() -> None:
    """Ready a node process before its module is imported: signal watcher, one BLAS thread."""
    install()
    single_thread_blas(os.environ)


def _run(node: str) -> None:
    """Prepare, then import and run ``invpend_ros.nodes.<node>``."""
    prepare()
    sys.exit(importlib.import_module(f"invpend_ros.nodes.{node}").main())


def plant() -> None:
    """Console entry point ``plant``."""
    _run("plant")


def estimator() -> None:
    """Console entry point ``estimator``."""
    _run("estimator")


def controller() -> None:
    """Console entry point ``controller``."""
    _run("controller")


def monitor() -> None:
    """Console entry point ``monitor``."""
    _run("monitor")


def loop() -> None:
    """Console entry point ``loop``: plant, estimator and controller in one process."""
    _run("loop")


if __name__ == "__main__":
    if len(sys.argv) < 2 or sys.argv[1] not in NODES:
        sys.exit(f"usage: python -m invpend_ros.nodes.start {{{','.join(NODES)}}} [args]")
    node = sys.argv.pop(1)
    _run(node)
