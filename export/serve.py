"""``s2r serve POLICY``: serve an exported policy to the robot computer over a websocket
(protocol ``s2r-serve/1``, msgpack payloads, ``export/protocol.py``).

On connect the server sends the sidecar (``hello``); each ``infer`` request is checked against it
(the same ``check_observation`` the client runs before sending) and answered with the action chunk
in robot units, or with an ``error`` naming what did not match. The artifact is loaded the way
``s2r eval-log`` loads it (``ExportedPolicy``). Every connection has its own thread; one lock
around the policy call runs one request at a time, so concurrent clients are safe.
"""
from __future__ import annotations

import errno
import os
import socket
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

from s2r.errors import S2RError
from s2r.export.protocol import DEFAULT_PORT, PROTOCOL, ServeSpec, check_observation, model_inputs, pack, unpack

if TYPE_CHECKING:
    from s2r.export.runtime import ExportedPolicy

# Intra-op threads for the policy: a batch-1 call gains little past a few threads, and the robot
# computer runs the drivers and the control loop beside it.
MAX_THREADS = 4


def default_threads() -> int:
    return max(1, min(MAX_THREADS, os.cpu_count() or 1))


class PolicyServer:
    """Serves one exported policy. The socket is bound in ``__init__`` (port 0: a free port, see
    ``port``), so a busy port or unknown host is an S2RError before anything is served.
    ``policy``: the artifact's path, or an ``ExportedPolicy`` already loaded (``threads`` is then
    the one it was loaded with). ``delay_ms`` is added before each reply (rehearses the robot side
    against a slower link)."""

    def __init__(self, policy: "str | Path | ExportedPolicy", host: str = "127.0.0.1", port: int = DEFAULT_PORT,
                 delay_ms: float = 0.0, threads: int | None = None, log: Callable[[str], None] = print) -> None:
        from websockets.sync.server import serve

        from s2r.export.runtime import ExportedPolicy

        if not 0 <= int(port) <= 65535:
            raise S2RError(f"Port {port} is not a TCP port. Give one from 1 to 65535 (0: any free port).")
        if delay_ms < 0:
            raise S2RError(f"The added reply delay must be >= 0 ms; got {delay_ms}.")
        self.policy = policy if isinstance(policy, ExportedPolicy) else \
            ExportedPolicy(policy, threads=threads or default_threads())
        _single_interop_thread()
        self.spec = ServeSpec.from_sidecar(self.policy.sidecar)
        self.delay_s = float(delay_ms) / 1e3
        self.log = log
        self.lock = threading.Lock()
        self.requests = 0
        self.connections = 0
        self.hello = pack({"type": "hello", "protocol": PROTOCOL, "policy": self.policy.path.name,
                           "runtime": self.policy.runtime, "sidecar": self.policy.sidecar})
        try:
            socket.getaddrinfo(host, int(port), type=socket.SOCK_STREAM)  # an unknown host, said as such
            # compression off: raw image bytes barely deflate and compressing costs latency
            self._server = serve(self._handle, host, int(port), compression=None,
                                 max_size=self.spec.max_message_bytes(), logger=_quiet_logger())
        except OSError as e:
            raise S2RError(_bind_problem(host, int(port), e)) from None
        self.host = host
        self.port = int(self._server.socket.getsockname()[1])
        self._thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    # ------------------------------------------------------------------ requests
    def answer(self, raw: bytes | str) -> dict[str, Any]:
        """The reply to one request message (an ``action`` or an ``error``)."""
        t0 = time.perf_counter()
        try:
            msg = unpack(raw)
        except ValueError as e:
            return {"type": "error", "id": None, "message": f"Bad request: {e}."}
        rid = msg.get("id")
        if msg["type"] != "infer":
            return {"type": "error", "id": rid,
                    "message": f"Unknown request type {msg['type']!r}; {PROTOCOL} accepts 'infer'."}
        try:
            inputs = model_inputs(self.spec, check_observation(self.spec, msg.get("obs")))
            with self.lock:
                t1 = time.perf_counter()
                actions = self.policy(*inputs)[0]
                infer_ms = (time.perf_counter() - t1) * 1e3
                self.requests += 1
        except S2RError as e:
            return {"type": "error", "id": rid, "message": str(e)}
        except Exception as e:  # noqa: BLE001 - one failed call must not take the robot's server down
            self.log(f"policy call failed: {type(e).__name__}: {e}")
            return {"type": "error", "id": rid,
                    "message": f"The policy failed on this observation ({type(e).__name__}: {str(e)[:300]})."}
        if self.delay_s:
            time.sleep(self.delay_s)
        return {"type": "action", "id": rid, "actions": actions, "units": self.spec.action_units,
                "layout": self.spec.action_layout, "control_mode": self.spec.control_mode,
                "infer_ms": infer_ms, "server_ms": (time.perf_counter() - t0) * 1e3}

    def _handle(self, ws: Any) -> None:
        from websockets.exceptions import ConnectionClosed

        with self.lock:
            self.connections += 1
        peer = "%s:%s" % tuple(ws.remote_address[:2]) if ws.remote_address else "?"
        self.log(f"client {peer} connected")
        try:
            ws.send(self.hello)
            for raw in ws:
                ws.send(pack(self.answer(raw)))
        except ConnectionClosed:
            pass
        self.log(f"client {peer} disconnected")

    # ------------------------------------------------------------------ life cycle
    def serve_forever(self) -> None:
        """Serve until ``shutdown`` (from another thread) or Ctrl-C (then shut down cleanly).

        The accept loop runs on its own thread while this one waits in short timed joins: Python
        runs a signal's handler only when the main thread wakes, and POSIX may hand the signal to
        any thread, so a main thread blocked in the accept loop's select() could sleep through it."""
        self.start()
        try:
            while self._thread.is_alive():
                self._thread.join(timeout=0.2)
        except KeyboardInterrupt:
            pass
        finally:
            self.shutdown()

    def start(self) -> "PolicyServer":
        """Serve from a background thread (tests, benches, embedding in a robot process)."""
        self._thread = threading.Thread(target=self._server.serve_forever, name=f"s2r-serve:{self.port}",
                                        daemon=True)
        self._thread.start()
        return self

    def shutdown(self) -> None:
        """Stop accepting, close open connections (1001 going away), wait for their threads."""
        self._server.shutdown(reason="s2r serve stopped")
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=10)

    def __enter__(self) -> "PolicyServer":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.shutdown()


def _single_interop_thread() -> None:
    """One inter-op thread: requests run one at a time, so a pool would only compete for cores."""
    import torch

    try:
        torch.set_num_interop_threads(1)
    except RuntimeError:  # already set, or parallel work already ran in this process
        pass


def _quiet_logger() -> Any:
    """websockets logs handshakes from port scanners and health checks as errors; keep them off
    the console (the server prints its own connect/disconnect lines)."""
    import logging

    logger = logging.getLogger("s2r.serve.websockets")
    logger.setLevel(logging.CRITICAL)
    return logger


def _bind_problem(host: str, port: int, e: OSError) -> str:
    where = f"{host}:{port}"
    if isinstance(e, socket.gaierror):
        return (f"Cannot serve on {where}: host {host!r} is not a known name or address ({e.strerror}). "
                "Give --host an address of this computer, e.g. 127.0.0.1 (this computer only) or 0.0.0.0 "
                "(every interface).")
    if e.errno == errno.EADDRINUSE:
        return (f"Cannot serve on {where}: the port is in use (another `s2r serve`, or another program). "
                "Stop it or pick another --port.")
    if e.errno in (errno.EACCES, errno.EPERM):
        return f"Cannot serve on {where}: ports below 1024 need administrator rights. Pick --port 1024 or above."
    if e.errno == errno.EADDRNOTAVAIL:
        return (f"Cannot serve on {where}: {host!r} is not an address of this computer. Give --host one "
                "of its addresses, 127.0.0.1, or 0.0.0.0 (every interface).")
    return f"Cannot serve on {where}: {e.strerror or e}."
