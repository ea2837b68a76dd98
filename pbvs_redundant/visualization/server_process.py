"""A meshcat server whose web and ZeroMQ sockets listen on one loopback address only.

meshcat 0.3.2's ``ZMQWebSocketBridge`` binds its ZeroMQ socket to ``host`` but starts the
tornado web server with ``Application.listen(port)``, which listens on every interface,
and it writes an IPv6 address into its URLs without brackets. The bridge below keeps
meshcat's routes and handlers, pins the web server to ``host`` and writes IPv6 URLs
(``tcp://[::1]:6000``) with IPv6 enabled on the ZeroMQ socket.

It runs as a file (``server.MeshcatServer`` starts it), so it imports nothing of the
package, and its folder is the process's ``sys.path[0]``: no module beside it may share a
name with the standard library (tests/test_layout.py checks). Run as
``python -m pbvs_redundant.visualization.server_process --host 127.0.0.1``; it prints
``zmq_url=...`` and ``web_url=...`` on two lines, then serves until killed. With
``--parent PID`` it also exits when process PID ends or closes the server's stdin (a
pipe whose write end PID holds), so a parent killed by any signal leaves no server
behind. If it cannot start it prints one line saying why on stderr and exits with
``EXIT_ADDRESS`` (the host or port cannot be listened on) or 1.
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import io
import ipaddress
import os
import sys
import threading
import time

#: Host names accepted besides loopback IP literals.
LOOPBACK_NAMES = ("localhost",)

#: Exit code of a server whose host or port cannot be listened on.
EXIT_ADDRESS = 2

#: How often the server checks that its parent is still there [s].
PARENT_POLL_INTERVAL = 0.5


def check_loopback(host: str) -> str:
    """``host`` if it names a loopback address, else ValueError (the server has no auth)."""
    if host in LOOPBACK_NAMES:
        return host
    try:
        loopback = ipaddress.ip_address(host).is_loopback
    except ValueError:
        loopback = False
    if not loopback:
        raise ValueError(
            f"host {host!r} is not a loopback address: the meshcat server has no "
            "authentication, so it only listens on 127.0.0.1, ::1 or localhost"
        )
    return host


def url_host(host: str) -> str:
    """``host`` as it appears in a URL: an IPv6 literal in brackets (``[::1]``)."""
    return f"[{host}]" if ":" in host else host


def listen_error(host: str, port: int | None, exc: OSError) -> str:
    """What a failed listen on ``host``:``port`` means, in one line."""
    reason = exc.strerror or str(exc)
    if exc.errno == errno.EADDRINUSE and port:
        return (
            f"port {port} on {host} is in use ({reason}): choose another port, or none "
            "to take the first free one from 7000"
        )
    if exc.errno in (errno.EADDRNOTAVAIL, errno.EAFNOSUPPORT):
        return (
            f"cannot listen on {host} ({reason}): this machine has no such loopback "
            "address; 127.0.0.1 is the IPv4 one"
        )
    where = f"{host}:{port}" if port else host
    return f"cannot listen on {where} ({reason})"


def check_listen(host: str, port: int | None = None) -> None:
    """ValueError (from ``listen_error``) unless the web server could listen on ``host``:``port``.

    Binds and closes the sockets the web server would open (tornado's own
    ``bind_sockets``), so a port in use or an address this machine lacks is found before
    the server starts. ``port`` None checks the address only.
    """
    from tornado.netutil import bind_sockets

    try:
        sockets = bind_sockets(port or 0, host)
    except OSError as exc:
        raise ValueError(listen_error(host, port, exc)) from None
    for sock in sockets:
        sock.close()


def _bridge_class():
    import zmq
    from meshcat.servers.zmqserver import ZMQWebSocketBridge

    class LoopbackBridge(ZMQWebSocketBridge):
        """meshcat's bridge with the web server listening on ``address`` only."""

        def __init__(self, address: str, port: int | None = None):
            self.address = address
            if ":" in address:  # an IPv6 literal: ZeroMQ needs the option to bind it
                self.context.setsockopt(zmq.IPV6, 1)
            # meshcat formats its URLs from ``host``: the bracketed form keeps them valid.
            super().__init__(host=url_host(address), port=port)

        def make_app(self):
            app = super().make_app()
            listen = app.listen

            def listen_on_host(port, *args, **kwargs):
                kwargs["address"] = self.address
                return listen(port, *args, **kwargs)

            app.listen = listen_on_host
            return app

    return LoopbackBridge


def _exit_with(parent: int) -> None:
    """End this process when ``parent`` ends or closes our stdin (checked in two threads).

    The pipe reaches EOF however the parent dies, SIGKILL included; the parent-pid check
    covers a write end that a process forked by the parent still holds.
    """

    def stdin_closed():
        # The raw descriptor: a daemon thread blocked in sys.stdin's buffer would hold its
        # lock while the interpreter shuts down (a fatal error on an early exit).
        with contextlib.suppress(OSError):
            while os.read(0, 4096):
                pass
        os._exit(0)

    def parent_gone():
        while os.getppid() == parent:
            time.sleep(PARENT_POLL_INTERVAL)
        os._exit(0)

    for watch in (stdin_closed, parent_gone):
        threading.Thread(target=watch, daemon=True).start()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--host", default="127.0.0.1", help="loopback address to listen on")
    parser.add_argument(
        "--port", type=int, default=None, help="web port (default: first free from 7000)"
    )
    parser.add_argument(
        "--parent",
        type=int,
        default=None,
        metavar="PID",
        help="exit when process PID ends or closes this server's stdin",
    )
    args = parser.parse_args(argv)
    if args.parent is not None:
        _exit_with(args.parent)
    try:
        host = check_loopback(args.host)
        check_listen(host)
    except ValueError as exc:
        print(exc, file=sys.stderr)
        return EXIT_ADDRESS
    # meshcat prints a line for every port it finds in use: kept out of the pipe, which
    # nobody reads before the URLs arrive.
    try:
        with contextlib.redirect_stderr(io.StringIO()):
            bridge = _bridge_class()(host, port=args.port)
    except OSError as exc:  # the web port: tornado's bind
        print(listen_error(host, args.port, exc), file=sys.stderr)
        return EXIT_ADDRESS
    except Exception as exc:  # noqa: BLE001 - meshcat raises a bare Exception with no free port
        print(f"{type(exc).__name__}: {' '.join(str(exc).split())}", file=sys.stderr)
        return 1
    print(f"zmq_url={bridge.zmq_url}")
    print(f"web_url={bridge.web_url}")
    sys.stdout.flush()
    # Nobody reads the pipes after start-up: a full pipe would block the server.
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    os.dup2(devnull, 2)
    try:
        bridge.run()
    except KeyboardInterrupt:
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
