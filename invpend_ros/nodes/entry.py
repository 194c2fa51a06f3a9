"""Console entry points of the nodes: the signal watcher first, then the node's module.

The node modules import numpy, scipy and python-control (a second or more); installing
:mod:`invpend_ros.nodes.shutdown` before that makes a Ctrl-C during start-up a clean, quiet
exit.  BLAS is also limited to one thread before numpy loads it (:func:`single_thread_blas`).
``python -m invpend_ros.nodes.entry <node> [args]`` runs the same path as
``ros2 run invpend_ros <node> [args]``.
"""

from __future__ import annotations

import importlib
import os
import sys
from typing import MutableMapping

from invpend_ros.nodes.shutdown import install

NODES = ("plant", "estimator", "controller", "monitor")
#: Thread-count variables of the BLAS/OpenMP builds numpy and scipy may load.
BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def single_thread_blas(environ: MutableMapping[str, str]) -> None:
    """Make BLAS single-threaded unless the user chose otherwise (set before numpy loads).

    The nodes' matrices are at most 9 × 9, where BLAS threads cannot help.  They do harm
    under SCHED_FIFO (``chrt -f``, ``bench --rt-priority``): OpenBLAS workers spin-wait at the
    node's real-time priority, which the scheduler does not time-slice, and with three nodes on
    two cores 2 of 3 estimators were still inside ``scipy.linalg.expm`` 8 s after the start
    (all 3 were spinning with one thread; docs/benchmarks.md).
    """
    for name in BLAS_THREAD_VARIABLES:
        environ.setdefault(name, "1")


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


if __name__ == "__main__":
    if len(sys.argv) < 2 or sys.argv[1] not in NODES:
        sys.exit(f"usage: python -m invpend_ros.nodes.entry {{{','.join(NODES)}}} [args]")
    node = sys.argv.pop(1)
    _run(node)
