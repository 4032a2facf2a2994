"""A meshcat server bound to the loopback interface only (``python -m crocas.models.meshcat_server``).

meshcat's own server binds its ZeroMQ socket to 127.0.0.1 but its web server to every interface;
this one passes ``address="127.0.0.1"`` to the web server too. It prints ``zmq_url=…`` and
``web_url=…`` like meshcat's, then serves until killed.
"""

from __future__ import annotations

from meshcat.servers.zmqserver import ZMQWebSocketBridge

HOST = "127.0.0.1"


class LoopbackBridge(ZMQWebSocketBridge):
    def make_app(self):
        app = super().make_app()
        listen = app.listen
        app.listen = lambda port, **kw: listen(port, address=HOST, **kw)
        return app


def main() -> None:
    bridge = LoopbackBridge(host=HOST)
    print(f"zmq_url={bridge.zmq_url}", flush=True)
    print(f"web_url={bridge.web_url}", flush=True)
    try:
        bridge.run()
    except KeyboardInterrupt:
        pass


if __name__ == "__main__":
    main()
