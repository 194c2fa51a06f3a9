"""Console entry points of the tools: ``main`` of each, and a quiet end when stdout closes.

``ros2 run invpend_ros robustness ... | head`` closes the pipe before the tool has written
everything; Python then raises BrokenPipeError at the next write (it ignores SIGPIPE).  A
command-line tool should stop as ``cat`` does: no traceback, exit status 128 + SIGPIPE
(Python's signal-module notes on SIGPIPE: point stdout at devnull so the exit flush cannot
raise again).  Ctrl-C outside a tool's own handling ends it with 130 and one line.
``python -m invpend_ros.tools.entry <tool> [args]`` runs the same path as
``ros2 run invpend_ros <tool> [args]``.
"""

from __future__ import annotations

import importlib
import os
import signal
import sys
from typing import NoReturn

#: Executable name → module whose ``main(argv=None) -> int`` it runs.
TOOLS = {"harness": "invpend_ros.tools.harness", "plot": "invpend_ros.tools.plot",
         "roa": "invpend_ros.tools.roa", "robustness": "invpend_ros.tools.robustness",
         "urdf": "invpend_ros.tools.urdf", "campaign": "invpend_ros.tools.campaign",
         "bench": "invpend_ros.bench.run", "dashboard": "invpend_ros.dashboard.server",
         "identify": "invpend_ros.tools.identify"}


def run(tool: str) -> NoReturn:
    """
    Run ``TOOLS[tool].main()`` and exit with its status.

    Parameters
    ----------
    tool : str
        A key of :data:`TOOLS`.
    """
    try:
        code = importlib.import_module(TOOLS[tool]).main()
        sys.stdout.flush()
    except BrokenPipeError:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        sys.exit(128 + signal.SIGPIPE)
    except KeyboardInterrupt:
        print(f"{tool}: interrupted", file=sys.stderr)
        sys.exit(128 + signal.SIGINT)
    sys.exit(code)


def harness() -> NoReturn:
    """Console entry point ``harness``."""
    run("harness")


def plot() -> NoReturn:
    """Console entry point ``plot``."""
    run("plot")


def roa() -> NoReturn:
    """Console entry point ``roa``."""
    run("roa")


def robustness() -> NoReturn:
    """Console entry point ``robustness``."""
    run("robustness")


def urdf() -> NoReturn:
    """Console entry point ``urdf``."""
    run("urdf")


def campaign() -> NoReturn:
    """Console entry point ``campaign``."""
    run("campaign")


def bench() -> NoReturn:
    """Console entry point ``bench``."""
    run("bench")


def dashboard() -> NoReturn:
    """Console entry point ``dashboard``."""
    run("dashboard")


if __name__ == "__main__":
    if len(sys.argv) < 2 or sys.argv[1] not in TOOLS:
        sys.exit(f"usage: python -m invpend_ros.tools.entry {{{','.join(TOOLS)}}} [args]")
    run(sys.argv.pop(1))


def identify() -> NoReturn:
    """Console entry point ``identify``."""
    run("identify")
