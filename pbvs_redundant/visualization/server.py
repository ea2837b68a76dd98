"""The meshcat server of the viewers: started in a subprocess on a loopback address only.

``MeshcatServer`` starts ``server_process.py`` (meshcat's bridge pinned to one loopback
host, IPv6 included), reads its URLs, and stops it; the process also exits when its parent
dies. meshcat (a dependency of the package) is imported on first use.
"""

from __future__ import annotations

import atexit
import contextlib
import io
import os
import subprocess
import sys
import threading

from ..exceptions import ConfigError, PbvsError
from .server_process import check_loopback

__all__ = ["MeshcatServer", "ViewerDependencyError", "ViewerError"]

#: How long a meshcat server may take to start and to answer one request [s].
SERVER_START_TIMEOUT = 30.0
SERVER_REPLY_TIMEOUT = 120.0
#: How long a meshcat server may take to exit once it failed or was told to stop [s].
SERVER_EXIT_TIMEOUT = 5.0

_SERVER_SCRIPT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "server_process.py")


class ViewerError(PbvsError, RuntimeError):
    """The meshcat server could not start or stopped answering, or an export is not offline."""


class ViewerDependencyError(PbvsError, ImportError):
    """The optional meshcat dependency is missing."""


def _meshcat():
    try:
        import meshcat
        import meshcat.animation
        import meshcat.geometry
    except ImportError as exc:
        raise ViewerDependencyError(
            "the meshcat viewer needs meshcat, a dependency of pbvs_redundant missing from this "
            "environment: reinstall with pip install -e '.[full]'"
        ) from exc
    return meshcat


# ---------------------------------------------------------------------------- server
class MeshcatServer:
    """A meshcat server in a child process, listening on a loopback address only.

    meshcat's own ``Visualizer()`` starts a server whose web port listens on every
    interface; this one pins both the web and the ZeroMQ socket to ``host``. The server
    exits when this process ends, however it ends (SIGKILL included): it watches a pipe
    whose write end only this process holds.

    Args:
        host: Loopback address (``127.0.0.1``, ``::1`` or ``localhost``).
        port: Web port; default the first free one from 7000.
        timeout: Seconds to wait for the server to report its URLs.

    Attributes:
        zmq_url: Where Python clients send commands (``tcp://127.0.0.1:6000``).
        web_url: What a browser opens (``http://127.0.0.1:7000/static/``,
            ``http://[::1]:7000/static/``).

    Raises:
        ConfigError: ``host`` is not a loopback address, or the server cannot listen on
            it or on ``port`` (the server's own message: a port in use, an address this
            machine lacks).
        ViewerError: The server exited for another reason (its message), or did not
            report its URLs within ``timeout``.
    """

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int | None = None,
        timeout: float = SERVER_START_TIMEOUT,
    ):
        _meshcat()
        try:
            self.host = check_loopback(host)
        except ValueError as exc:
            raise ConfigError(str(exc)) from None
        args = [sys.executable, "-u", _SERVER_SCRIPT, "--host", self.host]
        args += ["--parent", str(os.getpid())]
        if port is not None:
            args += ["--port", str(int(port))]
        # A session of its own: Ctrl-C in a terminal reaches the parent, which closes us.
        # stdin is the pipe the server watches: it reaches EOF when this process dies.
        self.process = subprocess.Popen(
            args,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            start_new_session=True,
        )
        atexit.register(self.close)
        urls, ended = self._read_urls(timeout)
        if "zmq_url" not in urls or "web_url" not in urls:
            self._fail_start(timeout, ended)
        self.zmq_url = urls["zmq_url"]
        self.web_url = urls["web_url"]

    def _read_urls(self, timeout: float) -> tuple[dict[str, str], bool]:
        """The ``key=value`` lines the server prints once it listens (fewer if it exits),
        and whether its output ended (it exited) before ``timeout``."""
        lines: list[str] = []

        def read():
            for _ in range(2):
                line = self.process.stdout.readline().decode("utf-8", "replace").strip()
                if not line:
                    return
                lines.append(line)

        reader = threading.Thread(target=read, daemon=True)
        reader.start()
        reader.join(timeout)
        return dict(line.split("=", 1) for line in lines if "=" in line), not reader.is_alive()

    def _fail_start(self, timeout: float, ended: bool):
        """Stop the server that did not start and raise what it said."""
        from .server_process import EXIT_ADDRESS

        code = None
        if ended:  # its output ended: it is exiting, having said why on stderr
            with contextlib.suppress(subprocess.TimeoutExpired):
                code = self.process.wait(timeout=SERVER_EXIT_TIMEOUT)
        if code is None:
            self.close()
            raise ViewerError(
                f"the meshcat server on {self.host} did not report its URLs within {timeout:g} s"
            ) from None
        message = self._last_error_line()
        self.close()
        if code == EXIT_ADDRESS:
            raise ConfigError(message)
        raise ViewerError(
            f"the meshcat server on {self.host} exited with code {code} before listening: "
            f"{message or 'no error output'}"
        )

    def _last_error_line(self) -> str:
        """The last line the (exited) server wrote on stderr: what went wrong."""
        try:
            text = self.process.stderr.read().decode("utf-8", "replace")
        except (OSError, ValueError):
            return ""
        lines = [line.strip() for line in text.splitlines() if line.strip()]
        return lines[-1][-500:] if lines else ""

    @property
    def alive(self) -> bool:
        return self.process.poll() is None

    def visualizer(self):
        """A ``meshcat.Visualizer`` connected to this server (requests time out)."""
        meshcat = _meshcat()
        import zmq

        with contextlib.redirect_stdout(io.StringIO()):  # meshcat prints the URL itself
            try:
                window = _window_class()(self.zmq_url, start_server=False, server_args=[])
            except zmq.Again:
                raise ViewerError(
                    f"the meshcat server did not answer within {SERVER_REPLY_TIMEOUT:g} s "
                    "while connecting"
                ) from None
        return meshcat.Visualizer(window=window)

    def close(self) -> None:
        """Stop the server process (only the one this object started)."""
        atexit.unregister(self.close)
        proc = self.process
        if proc.stdin is not None and not proc.stdin.closed:
            with contextlib.suppress(OSError):
                proc.stdin.close()
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=SERVER_EXIT_TIMEOUT)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        for stream in (proc.stdout, proc.stderr):
            if stream is not None and not stream.closed:
                stream.close()

    def __repr__(self) -> str:
        state = "running" if self.alive else "stopped"
        return f"MeshcatServer({getattr(self, 'web_url', '?')!r}, {state})"


def _window_class():
    """meshcat's client window with a socket that times out and may connect over IPv6."""
    import zmq
    from meshcat.visualizer import ViewerWindow

    class Window(ViewerWindow):
        def connect_zmq(self):
            sock = self.context.socket(zmq.REQ)
            sock.setsockopt(zmq.IPV6, 1)  # tcp://[::1]:port; IPv4 addresses work as before
            sock.setsockopt(zmq.RCVTIMEO, int(SERVER_REPLY_TIMEOUT * 1000))
            sock.setsockopt(zmq.LINGER, 0)
            sock.connect(self.zmq_url)
            self.zmq_socket = sock

    return Window


