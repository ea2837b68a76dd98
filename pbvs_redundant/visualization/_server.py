"""A meshcat server whose web and ZeroMQ sockets listen on one loopback address only.

meshcat 0.3.2's ``ZMQWebSocketBridge`` binds its ZeroMQ socket to ``host`` but starts the
tornado web server with ``Application.listen(port)``, which listens on every interface.
The bridge below keeps meshcat's routes and handlers and only pins the web server to
``host``. Run as ``python -m pbvs_redundant.visualization._server --host 127.0.0.1``; it
prints ``zmq_url=...`` and ``web_url=...`` on two lines, then serves until killed.
"""

from __future__ import annotations

import argparse
import ipaddress
import os
import sys

#: Host names accepted besides loopback IP literals.
LOOPBACK_NAMES = ("localhost",)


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


def _bridge_class():
    from meshcat.servers.zmqserver import ZMQWebSocketBridge

    class LoopbackBridge(ZMQWebSocketBridge):
        """meshcat's bridge with the web server listening on ``self.host`` only."""

        def make_app(self):
            app = super().make_app()
            listen = app.listen

            def listen_on_host(port, *args, **kwargs):
                kwargs["address"] = self.host
                return listen(port, *args, **kwargs)

            app.listen = listen_on_host
            return app

    return LoopbackBridge


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--host", default="127.0.0.1", help="loopback address to listen on")
    parser.add_argument(
        "--port", type=int, default=None, help="web port (default: first free from 7000)"
    )
    args = parser.parse_args(argv)
    host = check_loopback(args.host)
    bridge = _bridge_class()(host=host, port=args.port)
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
