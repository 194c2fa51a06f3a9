"""One BLAS thread for a process whose matrices are small (set before numpy loads).  No rclpy.

The loop's matrices are at most 9 × 9 in a node and below 40 × 40 in the robustness tool,
where BLAS threads cannot help.  They do harm: under SCHED_FIFO (``chrt -f``,
``bench --rt-priority``) OpenBLAS workers spin-wait at the node's real-time priority, which the
scheduler does not time-slice, and on a loaded 2-core machine they only spin
(docs/benchmarks.md).  Import this module before numpy: it imports nothing heavy.
"""

from __future__ import annotations

from typing import MutableMapping

#: Thread-count variables of the BLAS/OpenMP builds numpy and scipy may load.
BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def single_thread_blas(environ: MutableMapping[str, str]) -> None:
    """
    Make BLAS single-threaded unless the user chose otherwise.

    Parameters
    ----------
    environ : mutable mapping of str to str
        The environment to change (``os.environ`` before numpy is imported); a variable of
        :data:`BLAS_THREAD_VARIABLES` already set keeps its value, the others become ``"1"``.
    """
    for name in BLAS_THREAD_VARIABLES:
        environ.setdefault(name, "1")
