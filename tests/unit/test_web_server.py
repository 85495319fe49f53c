"""``mower-ctl web``'s server (mower_ctl/web_server.py) over real sockets on 127.0.0.1: the
page's files, ``config.json``, the security headers, nothing else served; https with a
throwaway CA; the ``web`` section's refusals and the command line's exit codes."""

from __future__ import annotations

import hashlib
import http.client
import json
import re
import socket
import ssl
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from mower_ctl.config.operator import OperatorConfig
from mower_ctl.config.web import WebConfig
from mower_ctl.web_server import STATIC_DIR, make_server
from tests.mqtt_broker import ThrowawayCA, free_port

REPO = Path(__file__).resolve().parents[2]
HOST = "127.0.0.1"


@pytest.fixture
def serving(request):
    """A server of ``WebConfig(**request.param)`` in a thread; (port, tls context or None)."""
    kw = getattr(request, "param", {})
    web = WebConfig(bind_address=HOST, port=free_port(), **kw)
    server = make_server(web, OperatorConfig(robot_id="mower7"))
    t = threading.Thread(target=server.serve_forever, daemon=True)
    t.start()
    try:
        yield server.server_address[1]
    finally:
        server.shutdown()
        server.server_close()


def page(rel: str) -> str:
    """The URL path of one of the page's files, named relative to its folder (STATIC_DIR)."""
    return "/" + rel


def get(port: int, path: str, method: str = "GET", context: ssl.SSLContext | None = None):
    c = (
        http.client.HTTPSConnection(HOST, port, timeout=5, context=context)
        if context
        else http.client.HTTPConnection(HOST, port, timeout=5)
    )
    try:
        c.request(method, path)
        r = c.getresponse()
        return r.status, r.headers, r.read()  # headers: case-insensitive
    finally:
        c.close()


def test_the_page_and_its_files_are_served_with_a_strict_policy(serving):
    status, headers, body = get(serving, "/")
    assert status == 200 and headers["Content-Type"] == "text/html"
    assert b'<script src="app.js"' in body and b"vendor/mqtt/mqtt.min.js" in body
    csp = headers["Content-Security-Policy"]
    assert "default-src 'self'" in csp and "connect-src 'self' ws: wss:" in csp
    assert headers["X-Content-Type-Options"] == "nosniff"
    # every script and style the page names is served from here: nothing from elsewhere
    refs = re.findall(rb'(?:src|href)="([^"]+)"', body)
    assert refs and all(not r.startswith((b"http:", b"https:", b"//")) for r in refs), refs
    for ref in refs:
        if not ref.startswith(b"data:"):
            assert get(serving, page(ref.decode()))[0] == 200, ref


def test_the_vendored_client_is_the_one_its_source_note_names(serving):
    note = (STATIC_DIR / "vendor/mqtt/SOURCE").read_text()
    want = re.search(r"sha256 of mqtt.min.js\s+([0-9a-f]{64})", note).group(1)
    status, headers, body = get(serving, page("vendor/mqtt/mqtt.min.js"))
    assert status == 200 and "javascript" in headers["Content-Type"]
    assert hashlib.sha256(body).hexdigest() == want
    assert (STATIC_DIR / "vendor/mqtt/LICENSE.md").read_text().startswith("The MIT License")


@pytest.mark.parametrize("serving", [{"broker_ws_url": "wss://mower1.local:9443/"}], indirect=True)
def test_config_json_tells_the_broker_and_the_robot(serving):
    status, headers, body = get(serving, "/config.json")
    assert status == 200 and headers["Content-Type"] == "application/json"
    assert json.loads(body) == {"broker_ws_url": "wss://mower1.local:9443/", "robot_id": "mower7"}


def test_nothing_else_is_served(serving):
    assert get(serving, page("vendor/"))[0] == 404  # no listing
    assert get(serving, page("vendor/mqtt"))[0] in (301, 404)  # a folder: at most a redirect
    # nothing outside the page's folder: the project file one folder up, plain and encoded
    assert get(serving, page("..") + page("pyproject.toml"))[0] == 404
    assert get(serving, page("%2e%2e") + page("pyproject.toml"))[0] == 404
    assert get(serving, "/", method="POST")[0] == 501
    assert get(serving, "/", method="PUT")[0] == 501


def test_https_with_the_sites_own_ca(tmp_path):
    ca = ThrowawayCA.make(tmp_path / "tls")
    web = WebConfig(bind_address=HOST, port=free_port(), cert_file=str(ca.server_cert),
                    key_file=str(ca.server_key))  # fmt: skip
    server = make_server(web, OperatorConfig())
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        port = server.server_address[1]
        trusted = ssl.create_default_context(cafile=str(ca.ca_file))
        assert get(port, "/config.json", context=trusted)[0] == 200
        with pytest.raises(ssl.SSLCertVerificationError):
            get(port, "/", context=ssl.create_default_context())  # without the CA: refused
        # a plain-text client on the https port gets nothing, and the server serves on
        with pytest.raises((http.client.HTTPException, ConnectionError)):
            get(port, "/")
        assert get(port, "/", context=trusted)[0] == 200
        assert server.client_errors == 2  # the two broken handshakes, counted
    finally:
        server.shutdown()
        server.server_close()


@pytest.mark.parametrize(
    ("kw", "message"),
    [
        ({"bind_address": "localhost"}, "bind_address: an IP address"),
        ({"broker_ws_url": "http://127.0.0.1:9001/"}, "broker_ws_url: ws://HOST:PORT/"),
        ({"broker_ws_url": "ws://user@127.0.0.1:9001/"}, "no account"),
        ({"cert_file": "web.crt"}, "cert_file and key_file"),
    ],
)
def test_the_web_section_refuses_what_it_cannot_serve(kw, message):
    with pytest.raises(ValueError, match=message):
        WebConfig(**kw)


def run_web(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mower_ctl.cli", "web", *args], cwd=REPO,
                          capture_output=True, text=True, timeout=60)  # fmt: skip


def test_the_command_line_exits_2_on_a_bad_file_or_a_taken_port(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("web:\n  port: 0\n")
    r = run_web("--config", str(bad))
    assert r.returncode == 2 and "web.port" in r.stderr, r.stderr
    good = tmp_path / "good.yaml"
    good.write_text("{}\n")
    r = run_web("--config", str(good), "--bind", "localhost")
    assert r.returncode == 2 and "bind_address" in r.stderr, r.stderr
    with socket.socket() as taken:
        taken.bind((HOST, 0))
        taken.listen()
        port = taken.getsockname()[1]
        r = run_web("--config", str(good), "--port", str(port))
    assert r.returncode == 2 and f"cannot listen on 127.0.0.1:{port}" in r.stderr, r.stderr
