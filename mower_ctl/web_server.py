"""``mower-ctl web``: the operator's page, served by the vehicle (standard library only).

A small static server: the page's own files (``mower_ctl/web/``: HTML, CSS, the page's script
and the vendored MQTT client, nothing fetched from elsewhere) and ``/config.json``, which
tells the page where the broker's WebSockets listener is and which robot it shows. The page
is one more MQTT client of the broker (docs/operator.md): it logs in with the broker's
accounts, so this server never sees a password and holds no state. GET and HEAD only; no
directory listing; https with ``web.cert_file`` and ``web.key_file``.
"""

from __future__ import annotations

import json
import logging
import signal
import ssl
import sys
import threading
from functools import partial
from http import HTTPStatus
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

from mower_ctl.config.operator import OperatorConfig
from mower_ctl.config.web import WebConfig

log = logging.getLogger(__name__)
STATIC_DIR = Path(__file__).resolve().parent / "web"
# the page's own files and the broker's WebSockets only; no inline script, no frame (the MQTT
# client keeps its timers in a worker it makes from a blob: URL)
SECURITY_HEADERS = {
    "Content-Security-Policy": "default-src 'self'; connect-src 'self' ws: wss:; "
    "img-src 'self' data:; worker-src 'self' blob:; frame-ancestors 'none'; "
    "base-uri 'none'; form-action 'none'",
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "no-referrer",
    "Cache-Control": "no-cache",
}


def page_config(web: WebConfig, operator: OperatorConfig) -> dict:
    """``/config.json``: the broker's WebSockets URL ("" = the page's own host) and robot."""
    return {"broker_ws_url": web.broker_ws_url, "robot_id": operator.robot_id}


class PageHandler(SimpleHTTPRequestHandler):
    """The static files of STATIC_DIR and /config.json; nothing else."""

    server_version = "mower-ctl-web"
    sys_version = ""
    config_json = b"{}"
    timeout = 30  # a client silent this long is dropped (its own thread: nobody waits)

    def setup(self) -> None:
        super().setup()
        if isinstance(self.request, ssl.SSLSocket):  # the handshake in this client's thread
            self.request.do_handshake()

    def end_headers(self) -> None:
        for k, v in SECURITY_HEADERS.items():
            self.send_header(k, v)
        super().end_headers()

    def send_head(self):
        if self.path.split("?", 1)[0] == "/config.json":
            self.send_response(HTTPStatus.OK)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(self.config_json)))
            self.end_headers()
            return _Bytes(self.config_json)
        return super().send_head()

    def list_directory(self, path):
        self.send_error(HTTPStatus.NOT_FOUND, "no directory listing")
        return None

    def log_message(self, format: str, *args) -> None:  # noqa: A002 (the base's name)
        log.info("%s %s", self.address_string(), format % args)


class _Bytes:
    """What send_head returns for copyfile: a file-like object over bytes."""

    def __init__(self, data: bytes):
        self.data = data

    def read(self, n: int = -1) -> bytes:
        out, self.data = (self.data, b"") if n < 0 else (self.data[:n], self.data[n:])
        return out

    def close(self) -> None:
        self.data = b""


class PageServer(ThreadingHTTPServer):
    """A client that breaks off (a failed TLS handshake, a reset) is counted and logged in
    one line; the server serves on."""

    daemon_threads = True
    client_errors = 0

    def handle_error(self, request, client_address) -> None:
        self.client_errors += 1
        exc = sys.exc_info()[1]
        log.warning("web: client %s: %s", client_address[0], exc)


def make_server(web: WebConfig, operator: OperatorConfig) -> PageServer:
    """Bound (OSError when the address is not this computer's or is taken), not serving."""
    handler = type(
        "Handler",
        (PageHandler,),
        {"config_json": json.dumps(page_config(web, operator)).encode()},
    )
    server = PageServer((web.bind_address, web.port), partial(handler, directory=str(STATIC_DIR)))
    if web.cert_file:
        ctx = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
        ctx.minimum_version = ssl.TLSVersion.TLSv1_2
        try:
            ctx.load_cert_chain(web.cert_file, web.key_file)
        except (OSError, ssl.SSLError) as exc:
            server.server_close()
            raise ValueError(f"web.cert_file/key_file: cannot load them: {exc}") from None
        server.socket = ctx.wrap_socket(
            server.socket, server_side=True, do_handshake_on_connect=False
        )
    return server


def url_of(server: PageServer, tls: bool) -> str:
    host, port = server.server_address[:2]
    return f"{'https' if tls else 'http'}://{host}:{port}/"


def serve(web: WebConfig, operator: OperatorConfig) -> int:
    """Serve until SIGTERM or SIGINT; the exit code (0)."""
    server = make_server(web, operator)
    url = url_of(server, bool(web.cert_file))
    print(f"mower-ctl web: the operator's page on {url}", flush=True)
    done = threading.Event()

    def stop(_signum, _frame) -> None:
        done.set()

    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, stop)
    thread = threading.Thread(target=server.serve_forever, name="web", daemon=True)
    thread.start()
    done.wait()
    server.shutdown()
    server.server_close()
    return 0
