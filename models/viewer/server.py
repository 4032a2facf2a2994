"""A meshcat server bound to the loopback interface only (``python -m crocas.models.meshcat_server``).

meshcat's own server binds its ZeroMQ socket to 127.0.0.1 but its web server to every interface;
this one passes ``address="127.0.0.1"`` to the web server too. It prints ``zmq_url=…`` and
``web_url=…`` like meshcat's, then serves until killed or, with ``--parent PID``, until that
process (its parent) ends.
"""

from __future__ import annotations

import argparse
import os
import threading
import time

from meshcat.servers.zmqserver import ZMQWebSocketBridge

HOST = "127.0.0.1"


class LoopbackBridge(ZMQWebSocketBridge):
    def make_app(self):
        app = super().make_app()
        listen = app.listen
        app.listen = lambda port, **kw: listen(port, address=HOST, **kw)
        return app


def _exit_with_parent(parent: int) -> None:
    """Exit as soon as the process that started the server is gone (re-parented)."""
    while os.getppid() == parent:
        time.sleep(0.5)
    os._exit(0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--parent", type=int, default=None, help="exit when this process (our parent) ends")
    args = parser.parse_args()
    if args.parent is not None:
        threading.Thread(target=_exit_with_parent, args=(args.parent,), daemon=True).start()
    bridge = LoopbackBridge(host=HOST)
    print(f"zmq_url={bridge.zmq_url}", flush=True)
    print(f"web_url={bridge.web_url}", flush=True)
    try:
        bridge.run()
    except KeyboardInterrupt:
        pass


if __name__ == "__main__":
    main()
