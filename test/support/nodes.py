"""Helpers for the node tests: node processes, a test-side rclpy node, parameter calls."""

import itertools
import os
from pathlib import Path
import signal
import shutil
import subprocess
import sys
import time

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / 'config'
NODES = ('plant', 'estimator', 'controller')
#: How long a test waits for DDS discovery (a service, a matched reader): only a bound on a
#: wait for something that must happen, generous because a node's start-up (imports, DDS
#: participant) takes 10-30 s on the loaded 2-core machine; a passing test never waits it out.
DISCOVERY = 60.0
_counter = itertools.count(1)


def fresh_namespace():
    """Return a namespace no other test of this session uses, e.g. ``/t1234_3``."""
    return f'/t{os.getpid()}_{next(_counter)}'


def node_env():
    """Child environment: the session's DDS settings, and the repository on PYTHONPATH."""
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join(p for p in (str(ROOT), env.get('PYTHONPATH')) if p)
    env['PYTHONUNBUFFERED'] = '1'
    return env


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


class NodeProcess:
    """One node as a separate OS process (stdout/stderr to files)."""

    def __init__(self, name, namespace, params, log_dir, args=(), ros_args=(), tag='',
                 standby=False):
        """Start ``invpend_ros.nodes.<name>`` in namespace with the given params files.

        ``args`` go before ``--ros-args``, ``ros_args`` (e.g. remaps) after the params files;
        ``tag`` tells the logs of a restarted node apart.  ``standby``: the interpreter
        imports the node's module, then waits for :meth:`release` before it runs ``main``
        (a warm spare, as a supervisor would keep one: a restart without Python's start-up).
        """
        self.name = name
        self.log = Path(log_dir) / f'{namespace.strip("/")}_{name}{tag}.err'
        module = f'invpend_ros.nodes.{name}'
        run = (['-c', 'import sys; from invpend_ros.nodes.start import prepare; prepare(); '
                f'import {module} as m; sys.stdin.readline(); m.main()']
               if standby else ['-m', 'invpend_ros.nodes.start', name])
        cmd = [sys.executable, *run, *args, '--ros-args', '-r', f'__ns:={namespace}']
        for p in params:
            cmd += ['--params-file', str(p)]
        cmd += list(ros_args)
        self._err = open(self.log, 'w')
        self.proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=self._err,
                                     stdin=subprocess.PIPE if standby else subprocess.DEVNULL,
                                     env=node_env(), cwd=ROOT)
        self.signalled = False

    def release(self):
        """Let a standby process run its node."""
        self.proc.stdin.write(b'go\n')
        self.proc.stdin.close()

    def send(self, sig):
        """Send sig once (a second SIGINT during shutdown would kill the process)."""
        if self.proc.poll() is None and not self.signalled:
            self.proc.send_signal(sig)
            self.signalled = True

    def stop(self, sig=signal.SIGINT, timeout=20.0):
        """Send sig, wait for the exit; return (exit code, stderr)."""
        self.send(sig)
        try:
            code = self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            _dump_stacks(self.proc.pid, self.log)
            self.proc.kill()
            self.proc.wait()
            code = None
        if not self._err.closed:
            self._err.close()
        return code, self.log.read_text()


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


def stop_all(procs, sig=signal.SIGINT):
    """Stop every process (signal them all first, then wait); return {name: (code, err)}."""
    for p in procs.values():
        p.send(sig)
    return {n: p.stop(sig) for n, p in procs.items()}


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
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = Node('probe', namespace=namespace, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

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
        """Destroy the node and shut the context down."""
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def _named(name, value):
    from rcl_interfaces.msg import Parameter as ParameterMsg
    return ParameterMsg(name=name, value=value)
