"""Node processes, a test-side rclpy node (the probe), parameter layers, parameter calls.

A node process is the harness's :class:`~invpend_ros.tools.harness_parts.processes.NodeProcess`
(its own session, logs in files, the harness's environment) with what the tests add: it runs
the code the tests import, with arguments before ``--ros-args``, as a warm standby if asked,
and stops with a timeout that dumps the stacks of a hung node.
"""

import itertools
import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys
import time

from invpend_ros.nodes.ros.executor import make_executor
from invpend_ros.tools.harness_parts import processes
import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / 'config'
NODES = ('plant', 'estimator', 'controller')
#: How long a test waits for DDS discovery (a service, a matched reader): only a bound on a
#: wait for something that must happen, generous because a node's start-up (imports, DDS
#: participant) takes 10-30 s on the loaded 2-core machine; a passing test never waits it out.
DISCOVERY = 60.0
#: How long a node may take to exit after its stop signal before it counts as hung.  Not a
#: timing check: Fast DDS's participant deletion can busy-wait for tens of seconds while a
#: discovery callback is in flight (peers exiting at the same moment; seen twice as a monitor
#: in ``Node.destroy_node`` for > 20 s; docs/limits.md), which is slow, not hung.
STOP_TIMEOUT = 60.0
_counter = itertools.count(1)
#: Ends the launcher's own arguments; what follows is the harness's node command.
_COMMAND = '--invpend-test-command'
#: The prefix of the harness's command line ``[*prefix, *node_command(name), '--ros-args', …]``.
#: It drops ``node_command`` (the installed executable, which may be an older colcon build than
#: the code under test, or the module) and runs ``python -m invpend_ros.nodes.start <name>
#: [args] --ros-args …`` of the code the tests import (``node_env``: it is first on
#: PYTHONPATH).  A standby one imports the node's module first, then waits for SIGUSR1.
_LAUNCH = f"""\
import importlib, runpy, signal, sys
name, standby = sys.argv[1], sys.argv[2] == 'standby'
cut = sys.argv.index({_COMMAND!r})
args, ros = sys.argv[3:cut], sys.argv[sys.argv.index('--ros-args', cut):]
if standby:
    signal.pthread_sigmask(signal.SIG_BLOCK, {{signal.SIGUSR1}})
    from invpend_ros.nodes.start import prepare
    prepare()
    module = importlib.import_module('invpend_ros.nodes.' + name)
    signal.sigwait({{signal.SIGUSR1}})
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {{signal.SIGUSR1}})
    sys.argv = [name, *args, *ros]
    sys.exit(module.main())
sys.argv = ['invpend_ros.nodes.start', name, *args, *ros]
runpy.run_module('invpend_ros.nodes.start', run_name='__main__', alter_sys=True)
"""


def fresh_namespace():
    """Return a namespace no other test of this session uses, e.g. ``/t1234_3``."""
    return f'/t{os.getpid()}_{next(_counter)}'


def node_env():
    """Child environment: the session's DDS settings, the tested package first on PYTHONPATH."""
    return processes.with_package_path(os.environ)


def observer_layer(tmp_path, observers=1):
    """Write a params layer that makes the plant wait for the test's probe before sample 0.

    The probe's ``true_state`` reader is then matched when the loop starts: DDS matching can
    take seconds on a loaded machine, and a lockstep loop runs several periods per millisecond
    of it, so a probe that is merely created first may still miss the start.
    """
    path = tmp_path / 'observers.yaml'
    path.write_text(f'/**/plant:\n  ros__parameters:\n    observers: {observers}\n')
    return path


def lockstep_layer(tmp_path):
    """Write the extra params layer that switches a config to lockstep."""
    path = tmp_path / 'lockstep.yaml'
    path.write_text('/**:\n  ros__parameters:\n    time_mode: lockstep\n'
                    '    use_sim_time: true\n')
    return path


class NodeProcess(processes.NodeProcess):
    """One node as a separate OS process: the harness's, running the code under test.

    Its stdout and stderr go to ``<log_dir>/<namespace>_<name><tag>/<name>.std{out,err}.log``.
    """

    def __init__(self, name, namespace, params, log_dir, args=(), ros_args=(), tag='',
                 standby=False):
        """Start ``invpend_ros.nodes.<name>`` in namespace with the given params files.

        ``args`` go before ``--ros-args``, ``ros_args`` (e.g. remaps) after the params files;
        ``tag`` tells the logs of a restarted node apart.  ``standby``: the interpreter
        imports the node's module, then waits for :meth:`release` before it runs ``main``
        (a warm spare, as a supervisor would keep one: a restart without Python's start-up).
        """
        ros = ['-r', f'__ns:={namespace}']
        for p in params:
            ros += ['--params-file', str(p)]
        logs = Path(log_dir) / f'{namespace.strip("/")}_{name}{tag}'
        logs.mkdir(parents=True, exist_ok=True)
        launch = [sys.executable, '-c', _LAUNCH, name, 'standby' if standby else 'run', *args,
                  _COMMAND]
        super().__init__(name, [*ros, *ros_args], node_env(), logs, prefix=launch)
        self.installed = False      # the launcher runs the module, whatever node_command found
        self.log = self.stderr_path

    def __enter__(self):
        """Return the process; leaving the block stops it."""
        return self

    def __exit__(self, *exc):
        """Stop the process (if it still runs)."""
        self.stop()

    def release(self):
        """Let a standby process run its node."""
        self.send_signal(signal.SIGUSR1)

    def send(self, sig):
        """Send sig once (a second SIGINT during shutdown would end the process at once)."""
        if self.poll() is None and self.stop_signal is None:
            self.stop_signal = signal.Signals(sig).name
            self.send_signal(sig)

    def stderr(self):
        """Return what the node wrote to stderr."""
        try:
            return self.stderr_path.read_text(errors='replace')
        except OSError:
            return ''

    def stop(self, sig=signal.SIGINT, timeout=STOP_TIMEOUT):
        """Send sig, wait for the exit; return (exit code, stderr), code None if it hung."""
        return stop_all({self.name: self}, sig, timeout)[self.name]


def _dump_stacks(pid, log):
    """Append every thread's stack of a hung process to its log (if py-spy is installed)."""
    spy = shutil.which('py-spy')
    if spy is None:
        return
    out = subprocess.run([spy, 'dump', '--native', '--pid', str(pid)], capture_output=True,
                         text=True, timeout=60)
    with open(log, 'a') as f:
        f.write(f'\n--- did not exit; py-spy dump ---\n{out.stdout}{out.stderr}')


def start(namespace, params, log_dir, names=NODES):
    """Start the named nodes in namespace with the given params files."""
    return {n: NodeProcess(n, namespace, params, log_dir) for n in names}


def stop_all(procs, sig=signal.SIGINT, timeout=STOP_TIMEOUT):
    """Stop every process (signal them all first, then wait); return {name: (code, stderr)}.

    One still running ``timeout`` s after its signal gets its stacks appended to its log and
    is ended by the harness's :func:`~invpend_ros.tools.harness_parts.processes.stop_all`
    (SIGINT, SIGTERM, SIGKILL), which also closes every log; its code is then None.
    """
    for p in procs.values():
        p.send(sig)
    hung = set()
    for name, p in procs.items():
        try:
            p.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            _dump_stacks(p.proc.pid, p.stderr_path)
            hung.add(name)
    processes.stop_all(list(procs.values()), grace=0.0)
    return {n: (None if n in hung else p.poll(), p.stderr()) for n, p in procs.items()}


def run_config_error(node, params, extra_args=(), timeout=60.0, env=None):
    """Run a node expected to refuse its config; return (exit code, stderr, seconds).

    ``timeout`` only catches a node that hangs instead of exiting (exit code None then); it is
    no pass/fail threshold on the start-up time, which depends on the machine's load.
    ``env`` adds (or, with value None, removes) environment variables.
    """
    cmd = [sys.executable, '-m', 'invpend_ros.nodes.start', node, '--ros-args',
           '-r', f'__ns:={fresh_namespace()}']
    for p in params:
        cmd += ['--params-file', str(p)]
    t0 = time.monotonic()
    child_env = node_env()
    for key, value in (env or {}).items():
        if value is None:
            child_env.pop(key, None)
        else:
            child_env[key] = value
    proc = subprocess.Popen([*cmd, *extra_args], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, env=child_env, cwd=ROOT)
    try:
        _, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        _, err = proc.communicate()
        return None, err, timeout
    return proc.returncode, err, time.monotonic() - t0


def node_lines(stderr, node):
    """Lines of stderr written by the node itself as ``[<node>] ...`` (not DDS chatter)."""
    return [line for line in stderr.splitlines() if line.startswith(f'[{node}] ')]


class Probe:
    """A test-side rclpy node in its own context, spun on demand."""

    def __init__(self, namespace):
        """Create node ``probe`` in namespace, in a context of its own.

        Spun on the nodes' own executor (the harness's recorder's too): rclpy's
        SingleThreadedExecutor runs one callback per ``spin_once`` and rebuilds its wait set
        each time, which made the probe recording a fast lockstep loop the test's heaviest
        CPU user.  Its parameter and service calls are answered at the executor's full waits
        (at least every 20 ms).
        """
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = Node('probe', namespace=namespace, context=self.context)
        self.executor = make_executor(self.node)
        self.closed = False

    def __enter__(self):
        """Return the probe; leaving the block closes it."""
        return self

    def __exit__(self, *exc):
        """Close the probe."""
        self.close()

    def spin_until(self, condition, timeout):
        """Spin until condition() is true or timeout (s) passes; return condition()."""
        end = time.monotonic() + timeout
        while not condition() and time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.02)
        return condition()

    def spin_for(self, seconds):
        """Spin for a while."""
        self.spin_until(lambda: False, seconds)

    def call(self, future, timeout=DISCOVERY):
        """Spin until a future completes; return its result."""
        assert self.spin_until(future.done, timeout), 'no answer in time'
        return future.result()

    def parameters(self, node_name):
        """Return a ready AsyncParameterClient for a node of the probe's namespace."""
        client = AsyncParameterClient(self.node, node_name)
        assert self.spin_until(client.services_are_ready, 15.0), f'{node_name}: no services'
        return client

    def get(self, node_name, names):
        """Get parameter values as plain Python values."""
        client = self.parameters(node_name)
        response = self.call(client.get_parameters(list(names)))
        return {n: Parameter.from_parameter_msg(_named(n, v)).value
                for n, v in zip(names, response.values)}

    def set(self, node_name, parameters):
        """Set parameters; return the SetParametersResult list."""
        client = self.parameters(node_name)
        return self.call(client.set_parameters(parameters)).results

    def close(self):
        """Destroy the node and shut the context down (once)."""
        if self.closed:
            return
        self.closed = True
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def _named(name, value):
    from rcl_interfaces.msg import Parameter as ParameterMsg
    return ParameterMsg(name=name, value=value)


#: The realtime layer of the kill-and-restart tests.  Starting at rest upright, without
#: process noise and with little sensor noise, a 5 m pole (unstable pole at 1.5/s, not
#: 2.4/s) is still recoverable after the outage of a kill and restart (several seconds at
#: zero force on a heavily loaded machine).
SLOW_POLE = """/**:
  ros__parameters:
    link_lengths: [5.0]
    link_com: [5.0]
/**/plant:
  ros__parameters:
    initial_state: [0.0, 0.0, 0.0, 0.0]
    Vd: [0.0, 0.0, 0.0, 0.0]
    Vn: [1.0e-10, 1.0e-10, 1.0e-10, 1.0e-10]
"""
