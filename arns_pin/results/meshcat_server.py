"""The meshcat server, started so that it cannot hang the caller.

meshcat blocks forever in several failure cases (a port taken, a server that never answers).
:class:`MeshcatServer` starts meshcat's zmq/websocket bridge in a subprocess on given or free
ports, bounds every wait by a timeout, and stops the process on exit; :func:`offline_visualizer`
records a scene in-process for a static export without any server.
"""

from __future__ import annotations

import atexit
import contextlib
import os
import queue
import socket
import subprocess
import sys
import tempfile
import threading
import time
import warnings

from ..exceptions import ViewerError

DEFAULT_ZMQ_PORT = 6000  # meshcat's default zmq port
DEFAULT_WEB_PORT = 7000  # meshcat's default http port
SERVER_MARKER = "arns-pin-meshcat-server"

_SERVER_SCRIPT = f"""# {SERVER_MARKER}: meshcat's zmq/websocket bridge on given ports and host.
import os, sys, threading, time
from meshcat.servers.zmqserver import ZMQWebSocketBridge

zmq_url, host, web_port, parent = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])


class Bridge(ZMQWebSocketBridge):
    def make_app(self):
        app = super().make_app()
        listen = app.listen
        app.listen = lambda port, **kw: listen(port, address=host, **kw)
        return app


def watch_parent():
    while os.getppid() == parent:
        time.sleep(0.5)
    os._exit(0)


threading.Thread(target=watch_parent, daemon=True).start()
bridge = Bridge(zmq_url=zmq_url, host=host, port=web_port)
print("zmq_url=" + bridge.zmq_url, flush=True)
print("web_url=" + bridge.web_url, flush=True)
bridge.run()
"""




def _import_meshcat() -> None:
    """Import meshcat (and Pinocchio's meshcat visualizer, which imports it) once.

    meshcat 0.3 imports ``zmq.eventloop.ioloop``, which pyzmq >= 17 deprecates with a
    ``DeprecationWarning`` at import; that one warning is silenced here, nothing else.
    """
    with warnings.catch_warnings():
        warnings.filterwarnings(
            "ignore", message="zmq.eventloop.ioloop is deprecated", category=DeprecationWarning
        )
        import meshcat  # noqa: F401
        import meshcat.servers.zmqserver  # noqa: F401
        import pinocchio.visualize  # noqa: F401


def _port_free(host: str, port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind((host, port))
        except OSError:
            return False
    return True


def _free_port(host: str, avoid: set[int]) -> int:
    for _ in range(20):
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            s.bind((host, 0))
            port = s.getsockname()[1]
        if port not in avoid:
            return port
    raise ViewerError("could not find a free TCP port for the meshcat server")


def _pick_port(host: str, preferred: int, avoid: set[int]) -> int:
    if preferred not in avoid and _port_free(host, preferred):
        return preferred
    return _free_port(host, avoid)


def _timeout_window_class():
    _import_meshcat()
    import zmq
    from meshcat.visualizer import ViewerWindow

    class TimeoutWindow(ViewerWindow):
        """meshcat's client window whose every request gives up after ``timeout`` [s]."""

        def __init__(self, zmq_url: str, web_url: str, timeout: float):
            self.server_proc = None
            self.zmq_url = zmq_url
            self.web_url = web_url
            self.timeout = timeout
            self.connect_zmq()

        def connect_zmq(self) -> None:
            sock = self.context.socket(zmq.REQ)
            sock.setsockopt(zmq.LINGER, 0)
            sock.setsockopt(zmq.RCVTIMEO, int(self.timeout * 1000))
            sock.setsockopt(zmq.SNDTIMEO, int(self.timeout * 1000))
            sock.connect(self.zmq_url)
            self.zmq_socket = sock

        def _guard(self, call, *args):
            try:
                return call(*args)
            except zmq.Again as exc:
                raise ViewerError(
                    f"the meshcat server at {self.zmq_url} did not answer within "
                    f"{self.timeout:g} s"
                ) from exc

        def request_web_url(self) -> str:
            return self._guard(super().request_web_url)

        def send(self, command) -> None:
            return self._guard(super().send, command)

        def get_scene(self) -> str:
            return self._guard(super().get_scene)

        def close(self) -> None:
            self.zmq_socket.close(linger=0)

    return TimeoutWindow


class MeshcatServer:
    """A meshcat server subprocess on free ports; a context manager that always stops it.

    Attributes:
        process: The server process.
        zmq_url: ``tcp://HOST:PORT`` the Python client talks to.
        web_url: ``http://HOST:PORT/static/``, the page to open in a browser.
        timeout: Bound on the start-up and on every request [s].
    """

    def __init__(self, process: subprocess.Popen, zmq_url: str, web_url: str, timeout: float,
                 stderr, reader: threading.Thread) -> None:
        self.process = process
        self.zmq_url = zmq_url
        self.web_url = web_url
        self.timeout = timeout
        self._stderr = stderr
        self._reader = reader
        self._windows: list = []
        atexit.register(self.stop)

    @classmethod
    def start(
        cls,
        *,
        host: str = "127.0.0.1",
        zmq_port: int | None = None,
        web_port: int | None = None,
        timeout: float = 15.0,
        attempts: int = 3,
    ) -> MeshcatServer:
        """Start a server on ``zmq_port``/``web_port`` (default 6000/7000) or free ports.

        A preferred port that is taken is replaced by a free one from the OS.

        Raises:
            ViewerError: the server did not print its URLs within ``timeout`` [s], or exited.
        """
        if not timeout > 0:
            raise ViewerError(f"the meshcat start-up timeout must be > 0 [s], got {timeout}")
        deadline = time.monotonic() + timeout
        error = "no attempt"
        for _ in range(attempts):
            z = _pick_port(host, zmq_port or DEFAULT_ZMQ_PORT, set())
            w = _pick_port(host, web_port or DEFAULT_WEB_PORT, {z})
            server, error = cls._launch(host, z, w, deadline, timeout)
            if server is not None:
                return server
            if time.monotonic() >= deadline:
                break
        raise ViewerError(f"could not start the meshcat server within {timeout:g} s: {error}")

    @classmethod
    def _launch(cls, host, zmq_port, web_port, deadline, timeout):
        stderr = tempfile.TemporaryFile()
        args = [sys.executable, "-u", "-c", _SERVER_SCRIPT, f"tcp://{host}:{zmq_port}", host,
                str(web_port), str(os.getpid())]
        try:
            process = subprocess.Popen(args, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                       stderr=stderr)
        except OSError as exc:
            stderr.close()
            return None, f"cannot run {sys.executable}: {exc}"
        lines: queue.Queue = queue.Queue()

        def drain(stream) -> None:  # keeps the pipe from filling up for the server's lifetime
            for raw in iter(stream.readline, b""):
                lines.put(raw.decode("utf-8", "replace").strip())
            lines.put(None)

        reader = threading.Thread(target=drain, args=(process.stdout,), daemon=True)
        reader.start()
        urls: dict[str, str] = {}
        error = None
        while len(urls) < 2:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                error = "no answer (timeout)"
                break
            try:
                line = lines.get(timeout=min(remaining, 0.2))
            except queue.Empty:
                continue
            if line is None:
                with contextlib.suppress(subprocess.TimeoutExpired):
                    process.wait(timeout=5)
                stderr.seek(0)
                tail = stderr.read().decode("utf-8", "replace").strip().splitlines()[-3:]
                error = (f"the server exited with code {process.returncode}: "
                         + " | ".join(tail))
                break
            key, sep, value = line.partition("=")
            if sep and key in ("zmq_url", "web_url"):
                urls[key] = value
        if error is None:
            server = cls(process, urls["zmq_url"], urls["web_url"], timeout, stderr, reader)
            try:
                server.window().request_web_url()  # the zmq side answers
            except ViewerError as exc:
                server.stop()
                return None, str(exc)
            return server, None
        _release(process, reader, stderr)
        return None, error

    def window(self):
        """A new client window (meshcat ``ViewerWindow``) with request timeouts."""
        window = _timeout_window_class()(self.zmq_url, self.web_url, self.timeout)
        self._windows.append(window)
        return window

    def visualizer(self):
        """A ``meshcat.Visualizer`` connected to this server."""
        _import_meshcat()
        import meshcat

        return meshcat.Visualizer(window=self.window())

    @property
    def zmq_port(self) -> int:
        return int(self.zmq_url.rsplit(":", 1)[1])

    @property
    def web_port(self) -> int:
        return int(self.web_url.rsplit(":", 1)[1].split("/")[0])

    @property
    def alive(self) -> bool:
        return self.process.poll() is None

    def stop(self) -> None:
        """Terminate the server (kill it after 3 s); safe to call twice."""
        for window in self._windows:
            with contextlib.suppress(Exception):
                window.close()
        self._windows.clear()
        _release(self.process, self._reader, self._stderr)
        atexit.unregister(self.stop)

    def __enter__(self) -> MeshcatServer:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


def _terminate(process: subprocess.Popen) -> None:
    if process.poll() is None:
        process.terminate()
        try:
            process.wait(timeout=3)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(timeout=5)


def _release(process: subprocess.Popen, reader: threading.Thread, stderr) -> None:
    """Stop ``process``, let ``reader`` see the end of its stdout, close both files."""
    _terminate(process)
    reader.join(timeout=2.0)
    if process.stdout is not None and not reader.is_alive():
        process.stdout.close()
    stderr.close()


def pack_command(data: dict) -> bytes:
    """A lowered meshcat command as msgpack bytes, the same bytes as meshcat's own
    ``umsgpack.packb`` (its numpy arrays are ``umsgpack.Ext``, packed as the same extension
    types) from the C packer: a replay's animation is ~10^5 keys, which pure-Python umsgpack
    packs at ~10 us each."""
    import msgpack
    import umsgpack

    def extension(obj):
        if isinstance(obj, umsgpack.Ext):
            return msgpack.ExtType(obj.type, obj.data)
        raise TypeError(f"meshcat command holds an unpackable {type(obj).__name__}")

    return msgpack.packb(data, default=extension, use_bin_type=True)


class _Packed:
    """A part of a lowered command already in msgpack bytes (:func:`pack_with_parts`)."""

    __slots__ = ("data",)

    def __init__(self, data: bytes):
        self.data = data


def pack_with_parts(data: dict) -> bytes:
    """:func:`pack_command` of ``data`` whose values may be :class:`_Packed` bytes: each is
    written in place as it is. msgpack cannot take bytes as packed, so each is packed as one
    marker (a 16-byte random token in an extension) and the markers are replaced in the
    output; a marker found anywhere else (a chance of 2^-128) packs everything the slow way."""
    import msgpack
    import umsgpack

    token = os.urandom(16)
    parts: list[bytes] = []

    def extension(obj):
        if isinstance(obj, _Packed):
            parts.append(obj.data)
            return msgpack.ExtType(0x61, token)
        if isinstance(obj, umsgpack.Ext):
            return msgpack.ExtType(obj.type, obj.data)
        raise TypeError(f"meshcat command holds an unpackable {type(obj).__name__}")

    packed = msgpack.packb(data, default=extension, use_bin_type=True)
    pieces = packed.split(b"\xd8\x61" + token)  # fixext 16 of type 0x61
    if len(pieces) != len(parts) + 1:
        return pack_command(_unpacked(data))
    out = [pieces[0]]
    for part, piece in zip(parts, pieces[1:]):
        out += [part, piece]
    return b"".join(out)


def _unpacked(data):
    import msgpack

    if isinstance(data, _Packed):
        return msgpack.unpackb(data.data, raw=False, strict_map_key=False)
    if isinstance(data, dict):
        return {key: _unpacked(value) for key, value in data.items()}
    if isinstance(data, list):
        return [_unpacked(value) for value in data]
    return data


def lower_animation(command) -> dict:
    """``command.lower()`` of a meshcat ``SetAnimation``, each track that
    :func:`~.animation.packed_keys` packs from its array given as those bytes
    (:func:`pack_with_parts`): the same command, without a dict and a list per key."""
    from .animation import packed_keys

    def track(item) -> dict:
        keys = packed_keys(item)
        if keys is None:
            return item.lower()
        return {"name": str("." + item.name), "type": str(item.jstype), "keys": _Packed(keys)}

    animations = [{"path": path.lower(),
                   "clip": {"fps": clip.fps, "name": str(clip.name),
                            "tracks": [track(t) for t in clip.tracks.values()]}}
                  for path, clip in command.animation.clips.items()]
    return {"type": "set_animation", "animations": animations,
            "options": {"play": command.play, "repetitions": command.repetitions}, "path": ""}


def _offline_window():
    _import_meshcat()
    from meshcat.commands import SetAnimation
    from meshcat.servers.tree import SceneTree
    from meshcat.servers.zmqserver import ZMQWebSocketBridge
    from meshcat.visualizer import ViewerWindow

    class Reply:
        data = b""

        def send(self, data: bytes) -> None:
            self.data = data

    class OfflineBridge(ZMQWebSocketBridge):
        """meshcat's scene bookkeeping and page export (``handle_zmq``), without sockets."""

        def __init__(self) -> None:
            self.tree = SceneTree()
            self.websocket_pool = set()
            self.zmq_socket = Reply()

        def request(self, frames: list[bytes]) -> bytes:
            self.handle_zmq(frames)
            return self.zmq_socket.data

    class OfflineWindow(ViewerWindow):
        """A meshcat window that records the scene in-process; ``get_scene`` exports it."""

        def __init__(self) -> None:
            self.server_proc = None
            self.zmq_url = None
            self.web_url = None
            self.bridge = OfflineBridge()

        def connect_zmq(self) -> None:
            pass

        def send(self, command) -> None:
            if isinstance(command, SetAnimation):  # its keys packed from the arrays
                data = lower_animation(command)
                packed = pack_with_parts(data)
            else:
                data = command.lower()
                packed = pack_command(data)
            reply = self.bridge.request(
                [data["type"].encode("utf-8"), data["path"].encode("utf-8"), packed])
            if reply != b"ok":
                raise ViewerError(f"meshcat rejected a {data['type']} command: {reply!r}")

        def get_scene(self) -> str:
            return self.bridge.request([b"get_scene"]).decode("utf-8")

        def close(self) -> None:
            pass

    return OfflineWindow()


def offline_visualizer():
    """A ``meshcat.Visualizer`` without a server, for :func:`export_static_html`."""
    _import_meshcat()
    import meshcat

    return meshcat.Visualizer(window=_offline_window())


