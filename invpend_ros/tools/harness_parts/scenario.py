"""
What a harness run is: the :class:`Scenario`, the parameters each node gets, the override file.

The nodes read ``--params-file <yaml>`` and then the override file :func:`override_yaml`
writes; :meth:`Scenario.params` merges both as ROS 2 does (:mod:`invpend_ros.params.files`).
No rclpy.
"""

from __future__ import annotations

import shlex
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import yaml

from invpend_ros import interface as ifc
from invpend_ros.params import files as paramfile
from invpend_ros.params.schema import default

NODES = ("plant", "estimator", "controller")
#: The executable holding the three nodes in one process (``--compose``).
COMPOSED = "loop"


class HarnessError(RuntimeError):
    """The run could not be set up or did not complete; the message is one line."""


def default_params_file() -> Path:
    """Return ``config/single_full_state.yaml``, the demo's (:func:`~.params.files.config_file`).

    The first run must balance on a busy 2-core machine in realtime: the seed's cart-only
    ``single.yaml`` stands only 7.8 ms of latency (docs/robustness.md), the full-state loop
    172 ms.
    """
    return paramfile.config_file("single_full_state")


def load_params(path: str | Path) -> dict:
    """Read a ROS 2 parameter file; an unreadable one is a :class:`HarnessError`."""
    try:
        return paramfile.load(path)
    except paramfile.ParamFileError as exc:
        raise HarnessError(str(exc)) from None


def parse_set(item: str) -> tuple[str, str, Any]:
    """Split ``node.name=value`` into (node, name, YAML value); node ``*``/``all``: every node."""
    target, eq, text = item.partition("=")
    node, dot, name = target.strip().partition(".")
    if not eq or not dot or not node or not name:
        raise HarnessError(f"--set {item!r}: expected NODE.PARAM=VALUE, e.g. plant.seed=3")
    if node == "all":
        node = "*"
    if node != "*" and node not in NODES:
        raise HarnessError(f"--set {item!r}: unknown node {node!r} (plant, estimator, "
                           "controller, or * / all)")
    try:
        value = yaml.safe_load(text) if text.strip() else ""
    except yaml.YAMLError:
        raise HarnessError(f"--set {item!r}: value is not valid YAML") from None
    return node, name, value


def parse_launch_prefix(items: Sequence[str]) -> dict[str, list[str]]:
    """``NODE=COMMAND`` items (``all``/``*``: every node) as {node: argv prefix}."""
    out: dict[str, list[str]] = {}
    for item in items:
        node, eq, command = item.partition("=")
        node = "*" if node.strip() == "all" else node.strip()
        if not eq or (node != "*" and node not in NODES) or not command.strip():
            raise HarnessError(f"--launch-prefix {item!r}: expected NODE=COMMAND with NODE "
                               "plant, estimator, controller or all")
        for n in (NODES if node == "*" else (node,)):
            out[n] = shlex.split(command)
    return out


def _like(value: Any, base: Any) -> Any:
    """Give ints the float type of the file's value (ROS parameters are strictly typed)."""
    if isinstance(base, float) and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if isinstance(value, list) and isinstance(base, list) and base and \
            all(isinstance(b, float) for b in base):
        return [float(v) if isinstance(v, int) and not isinstance(v, bool) else v
                for v in value]
    return value


@dataclass
class Scenario:
    """What to run; ``None`` fields keep the params file's values."""

    params_file: Path = field(default_factory=default_params_file)
    duration: float = 10.0
    time_mode: str | None = None
    seed: int | None = None
    initial_state: list[float] | None = None
    sets: list[str] = field(default_factory=list)
    namespace: str = ""
    domain_id: int | None = None
    out: Path | None = None
    timeout: float | None = None
    startup_timeout: float = 30.0
    stall_timeout: float = 10.0
    verbose: bool = False
    plot: bool = True
    #: per node, a command the node runs under (``ip netns exec <ns>``, ``taskset -c 1``…)
    launch_prefix: dict[str, list[str]] = field(default_factory=dict)
    #: run the three nodes in one process (the ``loop`` executable) instead of three
    compose: bool = False

    def processes(self) -> dict[str, list[str]]:
        """Map each executable to start to its launch prefix: the three nodes, or ``loop``.

        Composed, the three nodes share one process, so they must share one prefix.
        """
        if not self.compose:
            return {n: list(self.launch_prefix.get(n, ())) for n in NODES}
        prefixes = {tuple(self.launch_prefix.get(n, ())) for n in NODES}
        if len(prefixes) > 1:
            raise HarnessError("--compose: the three nodes run in one process, so one "
                               "--launch-prefix for all of them (all=COMMAND)")
        return {COMPOSED: list(prefixes.pop())}

    def params(self) -> dict[str, dict]:
        """Parameters every node gets from the params file and then the override file."""
        docs = [load_params(self.params_file), yaml.safe_load(override_yaml(self))]
        return {n: paramfile.node_params(docs, n, self.namespace) for n in NODES}

    def resolved_time_mode(self) -> str:
        """``--time-mode``, else the plant's ``time_mode`` from the file, else the schema's."""
        mode = self.time_mode
        if mode is None:
            plant = paramfile.node_params(load_params(self.params_file), "plant", self.namespace)
            mode = plant.get("time_mode", default("time_mode"))
        if mode not in ifc.TIME_MODES:
            raise HarnessError(f"time_mode: must be {' or '.join(ifc.TIME_MODES)}, got {mode!r}")
        return mode

    def overrides(self) -> dict[str, dict]:
        """Per-node parameters the harness adds on top of the params file."""
        doc = load_params(self.params_file)
        base = {n: paramfile.node_params(doc, n, self.namespace) for n in NODES}
        mode = self.resolved_time_mode()
        out: dict[str, dict] = {n: {"time_mode": mode} for n in NODES}
        out["plant"]["observers"] = 1   # the plant waits for the recorder before sample 0
        if mode == ifc.LOCKSTEP:
            for n in NODES:
                out[n]["use_sim_time"] = True
        if self.seed is not None:
            out["plant"]["seed"] = int(self.seed)
        if self.initial_state is not None:
            out["plant"]["initial_state"] = [float(v) for v in self.initial_state]
        for item in self.sets:
            node, name, value = parse_set(item)
            for n in (NODES if node == "*" else (node,)):
                out[n][name] = _like(value, base[n].get(name))
        return out


def override_yaml(scenario: Scenario) -> str:
    """Return the generated override file: one fully qualified section per node."""
    doc = {paramfile.node_fqn(n, scenario.namespace): {"ros__parameters": v}
           for n, v in scenario.overrides().items()}
    return yaml.safe_dump(doc, sort_keys=False, default_flow_style=None)
