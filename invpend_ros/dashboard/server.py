"""
The ``dashboard`` executable: a live web page of the loop, served by aiohttp.

``ros2 run invpend_ros dashboard [--host 127.0.0.1] [--port 8080] [--rate 25] [--push-force F]
[--allow-host NAME]… [--no-token] [--ros-args …]`` serves one page (``page.html``, shipped in
the package) at ``/`` and a WebSocket at ``/ws``: the node's snapshot goes out ``--rate`` times
a second, the page's requests come in, are validated by :mod:`invpend_ros.dashboard.commands`,
and are answered with ``{"type": "result", "op": …, "ok": …, "reason": …}``.

Every request passes :class:`~invpend_ros.dashboard.guard.Guard` first (DNS rebinding):
bound to loopback (the default), its ``Host`` must be ``127.0.0.1``, ``localhost``, ``[::1]``
or an ``--allow-host`` name, with the port; bound beyond loopback (``--host``), it must carry
the token printed at start in the URL (``?token=…``, then a cookie), unless ``--no-token``
(only with ``--allow-host``) puts the Host allow-list back in its place.  See
docs/dashboard.md, "Security".
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import signal
import sys
from typing import Any, Awaitable, Callable, Sequence
from urllib.parse import urlsplit

from aiohttp import web, WSMsgType

from invpend_ros.dashboard.commands import Command, CommandError, PARAMS, parse
from invpend_ros.dashboard.guard import (Guard, guard_for, is_loopback, printable, split_host,
                                         url_line)
from invpend_ros.dashboard.page import page_html

CALL_TIMEOUT = 5.0   # s, for a node's service to answer
#: Pause: the plant first (the simulation stops, nothing is in flight), then the others;
#: resume in the reverse order, so the plant's next sample finds its peers active.
PAUSE_ORDER = ("plant", "controller", "estimator")


def _ros_future(future: Any) -> asyncio.Future:
    """Return an asyncio future completed (in the running loop) with the rclpy ``future``."""
    loop = asyncio.get_running_loop()
    out = loop.create_future()

    def done(f: Any) -> None:
        def settle() -> None:
            if out.done():
                return
            if f.exception() is not None:
                out.set_exception(f.exception())
            else:
                out.set_result(f.result())
        loop.call_soon_threadsafe(settle)
    future.add_done_callback(done)
    return out


async def _answer(future: Any, what: str) -> Any:
    """Await an rclpy future with a timeout; raise CommandError when there is no service."""
    if future is None:
        raise CommandError(f"{what}: service not available")
    try:
        return await asyncio.wait_for(_ros_future(future), CALL_TIMEOUT)
    except asyncio.TimeoutError:
        raise CommandError(f"{what}: no answer within {CALL_TIMEOUT:g} s") from None


class Dashboard:
    """The aiohttp application around one :class:`~invpend_ros.dashboard.node.DashboardNode`."""

    def __init__(self, node: Any, rate: float, guard: Guard | None = None) -> None:
        """Serve ``node``'s snapshot ``rate`` times per second to every page ``guard`` lets in.

        The default guard is the loopback allow-list with no token.
        """
        self.node = node
        self.period = 1.0 / rate
        self.guard = guard or Guard()
        self.app = web.Application(middlewares=[self.guard.middleware])
        self.app.add_routes([web.get("/", self.index), web.get("/ws", self.websocket)])

    async def index(self, request: web.Request) -> web.Response:
        """Serve the page (no external assets: scripts and styles are inline)."""
        return web.Response(text=page_html(), content_type="text/html",
                            headers={"Cache-Control": "no-store",
                                     "Content-Security-Policy": "default-src 'self'; "
                                     "script-src 'unsafe-inline'; style-src 'unsafe-inline'; "
                                     "connect-src 'self'"})

    async def websocket(self, request: web.Request) -> web.WebSocketResponse:
        """Stream snapshots; take requests (another site's page is refused: Origin check)."""
        origin = request.headers.get("Origin")
        if origin is not None and urlsplit(origin).netloc != request.host:
            raise web.HTTPForbidden(text="dashboard: cross-origin WebSocket refused")
        ws = web.WebSocketResponse(max_msg_size=1 << 16)
        await ws.prepare(request)
        sender = asyncio.create_task(self._stream(ws))
        params = asyncio.create_task(self._send_params(ws))
        try:
            async for msg in ws:
                if msg.type == WSMsgType.TEXT:
                    await ws.send_str(json.dumps(await self.handle(msg.data)))
                elif msg.type == WSMsgType.BINARY:
                    await ws.send_str(json.dumps(_result("?", "message: expected text")))
        except ConnectionError:   # the page went away while we answered it: nothing to tell
            pass
        finally:
            for task in (sender, params):
                task.cancel()
                # a page closed mid-send ends its sender with a ConnectionResetError: expected
                with contextlib.suppress(asyncio.CancelledError, ConnectionError):
                    await task
        return ws

    async def current_params(self) -> dict[str, list[float]]:
        """Read the live parameters the page edits from the nodes (absent: left out)."""
        out = {}
        for key, (node, name) in PARAMS.items():
            try:
                answer = await _answer(self.node.get_parameters(node, [name]), node)
            except CommandError:
                continue
            out[key] = list(answer.values[0].double_array_value)
        return out

    async def _send_params(self, ws: web.WebSocketResponse) -> None:
        """Send the page the current parameter values, once every node has answered."""
        values: dict[str, list[float]] = {}
        while not ws.closed and len(values) < len(PARAMS):
            values = await self.current_params()
            if values:
                await ws.send_str(json.dumps({"type": "params", "values": values}))
            await asyncio.sleep(1.0)

    async def _stream(self, ws: web.WebSocketResponse) -> None:
        loop = asyncio.get_running_loop()
        next_t = loop.time()
        while not ws.closed:
            snap = self.node.snapshot()
            snap["type"] = "state"
            await ws.send_str(json.dumps(snap, allow_nan=False))
            next_t += self.period
            await asyncio.sleep(max(0.0, next_t - loop.time()))

    async def handle(self, raw: str) -> dict[str, Any]:
        """Validate and carry out one page request; return the result for the page."""
        op = "?"
        try:
            command = parse(raw)
            op = command.op
            handler: Callable[[Command], Awaitable[str]] = getattr(self, f"_do_{op}")
            return _result(op, None, await handler(command))
        except CommandError as exc:
            return _result(op if exc.op == "?" else exc.op, str(exc))

    async def _do_setpoint(self, c: Command) -> str:
        self.node.publish_setpoint(c.value)
        return f"setpoint {c.value:g} m published"

    async def _do_push(self, c: Command) -> str:
        self.node.push(c.direction)
        return f"disturbance {c.direction * self.node.push_force:+g} N published"

    async def _do_reset(self, c: Command) -> str:
        response = await _answer(self.node.reset(), "plant/reset")
        if not response.success:
            raise CommandError(f"plant/reset: {response.message}")
        return response.message or "reset"

    async def _do_pause(self, c: Command) -> str:
        return await self._transition(PAUSE_ORDER, activate=False)

    async def _do_resume(self, c: Command) -> str:
        return await self._transition(PAUSE_ORDER[::-1], activate=True)

    async def _transition(self, nodes: Sequence[str], activate: bool) -> str:
        """Deactivate (or activate) ``nodes`` in order; stop at the first refusal."""
        verb = "activate" if activate else "deactivate"
        for node in nodes:
            answer = await _answer(self.node.change_state(node, activate),
                                   f"{node}/change_state")
            if not answer.success:
                raise CommandError(f"{node}: {verb} refused (not "
                                   f"{'inactive' if activate else 'active'}?)")
        return f"{', '.join(nodes)} {'active' if activate else 'inactive'}"

    async def _do_params(self, c: Command) -> str:
        refused, applied = [], []
        by_node: dict[str, list[tuple[str, list[float]]]] = {}
        for (node, name), values in c.params.items():
            by_node.setdefault(node, []).append((name, values))
        for node, values in by_node.items():
            answer = await _answer(self.node.set_parameters(node, values), f"{node} parameters")
            for (name, _), result in zip(values, answer.results):
                if result.successful:
                    applied.append(f"{node}.{name}")
                else:
                    refused.append(f"{node}.{name}: {result.reason}")
        if refused:
            raise CommandError("; ".join(refused) + (f" (applied: {', '.join(applied)})"
                                                     if applied else ""))
        return "applied " + ", ".join(applied)


def _result(op: str, error: str | None, detail: str = "") -> dict[str, Any]:
    return {"type": "result", "op": op, "ok": error is None, "reason": error or detail}


def parse_args(argv: Sequence[str]) -> argparse.Namespace:
    """Parse the dashboard's options (the ``--ros-args`` part is rclpy's)."""
    ap = argparse.ArgumentParser(prog="dashboard", description=__doc__.strip().splitlines()[0])
    ap.add_argument("--host", default="127.0.0.1",
                    help="address to bind (default 127.0.0.1; beyond loopback a token is "
                         "required, printed in the URL at start)")
    ap.add_argument("--port", type=int, default=8080, help="TCP port (default 8080; 0: any)")
    ap.add_argument("--rate", type=float, default=25.0, help="page updates per s (20-60)")
    ap.add_argument("--push-force", type=float, default=20.0,
                    help="force of a push-left/right disturbance, N (default 20)")
    ap.add_argument("--allow-host", action="append", default=[], metavar="NAME[:PORT]",
                    help="let requests whose Host is NAME (with the port) in, beside "
                         "127.0.0.1, localhost and [::1]; repeatable")
    ap.add_argument("--no-token", action="store_true",
                    help="bound beyond loopback, require no token: only the loopback names, "
                         "the bound address and --allow-host names are let in (needs "
                         "--allow-host)")
    args = ap.parse_args(argv)
    if not 0 <= args.port <= 65535:
        ap.exit(2, f"dashboard: --port: must be 0-65535, got {args.port}\n")
    if not 20.0 <= args.rate <= 60.0:
        ap.exit(2, f"dashboard: --rate: must be 20-60 per s, got {args.rate:g}\n")
    if not 0.0 < args.push_force <= 1000.0:
        ap.exit(2, f"dashboard: --push-force: must be in (0, 1000] N, got {args.push_force:g}\n")
    for value in args.allow_host:
        try:
            split_host(value)
        except ValueError as exc:
            ap.exit(2, f"dashboard: --allow-host: {exc}\n")
    if args.no_token and not is_loopback(args.host) and not args.allow_host:
        ap.exit(2, f"dashboard: --no-token: binding {printable(args.host)} without a token "
                "needs --allow-host NAME (the names its users open it by)\n")
    return args


async def serve(dashboard: Dashboard, host: str, port: int,
                stop: asyncio.Event | None = None) -> None:
    """Serve until SIGINT or SIGTERM (or until ``stop`` is set, when it is given)."""
    runner = web.AppRunner(dashboard.app, handle_signals=False)
    await runner.setup()
    site = web.TCPSite(runner, host, port)
    await site.start()
    bound = runner.addresses[0] if runner.addresses else (host, port)
    print(url_line(dashboard.guard, bound[0], bound[1]), flush=True)
    if stop is None:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)
    try:
        await stop.wait()
    finally:
        await runner.cleanup()


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point ``dashboard``."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    from rclpy.utilities import remove_ros_args

    from invpend_ros.dashboard.node import DashboardNode

    argv = list(sys.argv if argv is None else argv)
    args = parse_args(remove_ros_args(argv)[1:])
    guard = guard_for(args)
    if not is_loopback(args.host):
        how = ("and has the token (in the URL below)" if guard.token is not None else
               "by the names " + ", ".join(guard.names + guard.with_port) + " (no token)")
        print(f"dashboard: warning: binding {args.host}: anyone who reaches it {how} can move "
              "the pendulum and change the gains", file=sys.stderr, flush=True)
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    node = DashboardNode(args.push_force)
    node.start()
    try:
        asyncio.run(serve(Dashboard(node, args.rate, guard), args.host, args.port))
    except OSError as exc:
        print(f"dashboard: --host/--port: cannot listen on {args.host}:{args.port}: "
              f"{exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        pass
    finally:
        node.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
