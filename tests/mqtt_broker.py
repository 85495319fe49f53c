"""A real Mosquitto broker for tests (issue 16), and a plain paho client to talk to it.

``Broker`` runs Debian's ``mosquitto`` on 127.0.0.1 only, on free ports, from a configuration
generated in a temporary directory: the SHIPPED drop-in (systemd/mosquitto/mower-ctl.conf) with
its loopback ports (MQTT and the operator page's WebSockets) and file paths replaced, plus
``persistence false``, a log file and, when asked, TLS listeners (MQTT and WebSockets) with a
throwaway CA made by the ``openssl`` command line. The password
file is made with ``mosquitto_passwd -b``; the ACL is the SHIPPED template
(systemd/mosquitto/mower-ctl.acl) rendered for the given robot ids. Nothing binds or connects
to any address but 127.0.0.1.

Without mosquitto (or mosquitto_passwd, or openssl for TLS) the calling test is skipped and
says why, unless MOWER_REQUIRE_BROKER=1 (CI sets it): then it fails.

    with Broker(tmp_path, robot_ids=("mower1",), tls=True) as broker:
        broker.url("operator")            # mqtt://operator@127.0.0.1:PORT
        broker.password_file("operator")  # a 0600 file holding that password
        with Peer(broker, "viewer") as viewer:
            viewer.subscribe("mower/+/state")
            viewer.expect("mower/mower1/state")
"""

from __future__ import annotations

import os
import pwd
import re
import secrets
import shutil
import signal
import socket
import ssl
import subprocess
import threading
import time
import uuid
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import paho.mqtt.client as mqtt
import pytest
from paho.mqtt.enums import CallbackAPIVersion
from paho.mqtt.reasoncodes import ReasonCode

ROOT = Path(__file__).resolve().parents[1]
SHIPPED_CONF = ROOT / "systemd/mosquitto/mower-ctl.conf"
SHIPPED_ACL = ROOT / "systemd/mosquitto/mower-ctl.acl"
ROBOT_ID = "@ROBOT_ID@"
HOST = "127.0.0.1"
ROLES = ("operator", "viewer", "homeassistant")
# Where Debian puts the broker; not on a normal user's PATH.
_SBIN = os.pathsep.join(("/usr/local/sbin", "/usr/sbin", "/sbin"))


def tool(name: str, why: str) -> str:
    """The path of a command, or skip the test (fail with MOWER_REQUIRE_BROKER=1)."""
    found = shutil.which(name, path=os.environ.get("PATH", "") + os.pathsep + _SBIN)
    if found:
        return found
    reason = f"{name} is not installed ({why}; apt-get install mosquitto mosquitto-clients openssl)"
    if os.environ.get("MOWER_REQUIRE_BROKER") == "1":
        pytest.fail(f"MOWER_REQUIRE_BROKER=1 but {reason}", pytrace=False)
    pytest.skip(reason)


def render_acl(template: str, robot_ids: Iterable[str]) -> str:
    """The ACL template for these robots: each ``user`` block that names @ROBOT_ID@ once per
    robot (its id in place of the placeholder), every other block once, comments kept."""
    ids = list(robot_ids)
    if not ids or any(not re.fullmatch(r"[A-Za-z0-9_-]+", i) for i in ids):
        raise ValueError(f"robot ids must be letters, digits, _ or -: {ids!r}")
    blocks: list[str] = []
    current: list[str] = []
    for line in template.splitlines(keepends=True):
        if line.startswith("user ") and current:
            blocks.append("".join(current))
            current = []
        current.append(line)
    blocks.append("".join(current))
    out = []
    for block in blocks:
        if ROBOT_ID in block:
            out.extend(block.replace(ROBOT_ID, rid) for rid in ids)
        else:
            out.append(block)
    return "".join(out)


SHIPPED_PORTS = {"mqtt": "1883", "websockets": "9001"}  # the drop-in's loopback listeners


def loopback_config(
    shipped: str, port: int, password_file: Path, acl_file: Path, ws_port: int
) -> list[str]:
    """The shipped drop-in's active lines with its loopback listeners on ``port`` (MQTT) and
    ``ws_port`` (WebSockets, the operator page's) and its files at the given paths. Refuses a
    listener on any other address (a test binds loopback only) and a drop-in whose loopback
    listeners or files moved (that is what this replaces)."""
    ports = {SHIPPED_PORTS["mqtt"]: str(port), SHIPPED_PORTS["websockets"]: str(ws_port)}
    wanted = {
        "password_file": (["/etc/mosquitto/passwd"], [str(password_file)]),
        "acl_file": (["/etc/mosquitto/mower-ctl.acl"], [str(acl_file)]),
    }
    seen: dict[str, int] = {}
    out = []
    for raw in shipped.splitlines():
        words = raw.split()
        if not words or words[0].startswith("#"):
            continue
        key, args = words[0], words[1:]
        if key == "listener":
            if len(args) != 2 or args[1] != HOST or args[0] not in ports:
                raise ValueError(
                    f"{SHIPPED_CONF.name}: expected listener {' or '.join(ports)} {HOST}"
                )
            key = f"listener {args[0]}"
            words = ["listener", ports[args[0]], HOST]
        elif key in wanted:
            if args != wanted[key][0]:
                raise ValueError(f"{SHIPPED_CONF.name}: expected {key} {' '.join(wanted[key][0])}")
            words = [key, *wanted[key][1]]
        seen[key] = seen.get(key, 0) + 1
        out.append(" ".join(words))
    needed = [*wanted, *(f"listener {p}" for p in ports)]
    missing = [k for k in needed if seen.get(k) != 1]
    if missing:
        raise ValueError(f"{SHIPPED_CONF.name}: needs exactly one of each of {missing}")
    return out


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((HOST, 0))
        return s.getsockname()[1]


def _openssl(args: list[str], cwd: Path) -> None:
    r = subprocess.run(
        [tool("openssl", "the test CA"), *args], cwd=cwd, capture_output=True, text=True, timeout=30
    )
    if r.returncode != 0:
        raise RuntimeError(f"openssl {' '.join(args[:2])} failed: {r.stderr[-2000:]}")


@dataclass(frozen=True)
class ThrowawayCA:
    """A throwaway CA, a server certificate for 127.0.0.1/localhost and a client certificate."""

    ca_file: Path
    server_cert: Path
    server_key: Path
    client_cert: Path
    client_key: Path

    @classmethod
    def make(cls, d: Path) -> ThrowawayCA:
        d.mkdir(parents=True, exist_ok=True)
        ec = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes"]
        _openssl(
            ["req", "-x509", *ec, "-keyout", "ca.key", "-out", "ca.crt", "-days", "2",
             "-subj", "/CN=mower-ctl test CA",
             "-addext", "basicConstraints=critical,CA:TRUE",
             "-addext", "keyUsage=critical,keyCertSign,cRLSign"],
            d,
        )  # fmt: skip
        uses = {
            "server": "subjectAltName=IP:127.0.0.1,DNS:localhost\nextendedKeyUsage=serverAuth\n",
            "client": "extendedKeyUsage=clientAuth\n",
        }
        for name, ext in uses.items():
            (d / f"{name}.ext").write_text("basicConstraints=CA:FALSE\n" + ext)
            cn = "127.0.0.1" if name == "server" else "mower-ctl test client"
            _openssl(["req", *ec, "-keyout", f"{name}.key", "-out", f"{name}.csr",
                      "-subj", f"/CN={cn}"], d)  # fmt: skip
            _openssl(
                ["x509", "-req", "-in", f"{name}.csr", "-CA", "ca.crt", "-CAkey", "ca.key",
                 "-set_serial", str(secrets.randbits(63)), "-days", "2",
                 "-extfile", f"{name}.ext", "-out", f"{name}.crt"],
                d,
            )  # fmt: skip
        for key in d.glob("*.key"):
            key.chmod(0o600)
        return cls(d / "ca.crt", d / "server.crt", d / "server.key", d / "client.crt",
                   d / "client.key")  # fmt: skip


class Broker:
    """Mosquitto on 127.0.0.1 (module docstring). ``accounts``: user -> password; by default
    one per robot id (the robot's user name is its id) and operator, viewer, homeassistant,
    with random passwords. ``tls``: a second listener with the test CA; ``client_cert``: that
    listener also requires a client certificate signed by it."""

    def __init__(
        self,
        tmp: Path,
        robot_ids: Iterable[str] = ("mower1",),
        accounts: Mapping[str, str] | None = None,
        *,
        tls: bool = False,
        client_cert: bool = False,
        ready_timeout_s: float = 5.0,
    ) -> None:
        self.exe = tool("mosquitto", "the MQTT broker of the tests")
        self.dir = Path(tmp) / f"mosquitto-{uuid.uuid4().hex[:8]}"
        self.dir.mkdir(parents=True)
        self.robot_ids = tuple(robot_ids)
        if accounts is None:
            accounts = {u: secrets.token_urlsafe(12) for u in (*self.robot_ids, *ROLES)}
        self.accounts = dict(accounts)
        self.ready_timeout_s = ready_timeout_s
        self.ca = ThrowawayCA.make(self.dir / "tls") if tls else None
        self.client_cert = client_cert
        self.log_file = self.dir / "mosquitto.log"
        self.out_file = self.dir / "mosquitto.out"
        self.conf_file = self.dir / "mosquitto.conf"
        self.passwd_file = self.dir / "passwd"
        self.acl_file = self.dir / "mower-ctl.acl"
        self._write_accounts()
        self._configure()
        self.proc: subprocess.Popen[bytes] | None = None
        self._started = False  # once started, the ports stay (restart() reuses them)

    # ---- files ----
    def _write_accounts(self) -> None:
        pw = self.passwd_file
        pw.touch(mode=0o600)
        passwd = tool("mosquitto_passwd", "the broker's password file")
        for user, password in self.accounts.items():
            r = subprocess.run(
                [passwd, "-b", str(pw), user, password], capture_output=True, text=True, timeout=30
            )
            if r.returncode != 0:
                raise RuntimeError(f"mosquitto_passwd {user}: {r.stdout}{r.stderr}")
        self.acl_file.write_text(render_acl(SHIPPED_ACL.read_text(), self.robot_ids))

    def _configure(self) -> None:
        """Pick free ports and write the configuration for them."""
        self.port = free_port()
        self.ws_port = free_port()
        self.tls_port = free_port() if self.ca is not None else None
        self.wss_port = free_port() if self.ca is not None else None
        shipped = loopback_config(SHIPPED_CONF.read_text(), self.port, self.passwd_file,
                                  self.acl_file, self.ws_port)  # fmt: skip
        lines = [
            "# generated by tests/mqtt_broker.py from " + SHIPPED_CONF.name,
            # as root, mosquitto would become the user mosquitto, who cannot read these files
            f"user {pwd.getpwuid(os.getuid()).pw_name}",
            "persistence false",
            f"log_dest file {self.log_file}",
            "log_type all",
            "connection_messages true",
            *shipped,
        ]
        if self.ca is not None:
            tls = [
                f"cafile {self.ca.ca_file}",
                f"certfile {self.ca.server_cert}",
                f"keyfile {self.ca.server_key}",
            ]
            lines += [
                f"listener {self.tls_port} {HOST}",
                *tls,
                f"require_certificate {'true' if self.client_cert else 'false'}",
                # the page over TLS: as the drop-in's commented wss listener
                f"listener {self.wss_port} {HOST}",
                "protocol websockets",
                *tls,
            ]
        self.conf_file.write_text("\n".join(lines) + "\n")

    def password(self, user: str) -> str:
        return self.accounts[user]

    def password_file(self, user: str) -> Path:
        """A file (mode 0600) holding only ``user``'s password and a newline (as echo writes)."""
        path = self.dir / f"password-{user}"
        path.touch(mode=0o600)
        path.chmod(0o600)
        path.write_text(self.accounts[user] + "\n")
        return path

    def url(self, user: str) -> str:
        return f"mqtt://{user}@{HOST}:{self.port}"

    def ws_url(self, tls: bool = False) -> str:
        """The WebSockets listener a browser connects to (no account: the page asks for it)."""
        if tls:
            if self.wss_port is None:
                raise ValueError("this broker has no TLS listener (Broker(..., tls=True))")
            return f"wss://{HOST}:{self.wss_port}/"
        return f"ws://{HOST}:{self.ws_port}/"

    def tls_url(self, user: str) -> str:
        if self.tls_port is None:
            raise ValueError("this broker has no TLS listener (Broker(..., tls=True))")
        return f"mqtts://{user}@{HOST}:{self.tls_port}"

    @property
    def ca_file(self) -> Path:
        if self.ca is None:
            raise ValueError("this broker has no TLS listener (Broker(..., tls=True))")
        return self.ca.ca_file

    def log_tail(self, n_chars: int = 3000) -> str:
        parts = []
        for f in (self.out_file, self.log_file):
            if f.exists() and f.stat().st_size:
                parts.append(f"--- {f.name}:\n{f.read_text(errors='replace')[-n_chars:]}")
        return "\n".join(parts) or "(mosquitto wrote nothing)"

    # ---- the process ----
    def start(self) -> Broker:
        """Start and wait until ready. A first start whose port another process took meanwhile
        (tests of other checkouts run at the same time) moves to new free ports, up to 3 times;
        a later start (restart()) keeps its ports or fails."""
        if self.running:
            raise RuntimeError("the broker is already running")
        for attempt in (1, 2, 3):
            self._launch()
            try:
                self.wait_ready()
                break
            except AssertionError:
                taken = not self.running and "Address already in use" in self.log_tail()
                if self._started or not taken or attempt == 3:
                    raise
                for f in (self.log_file, self.out_file):
                    f.unlink(missing_ok=True)
                self._configure()
        self._started = True
        return self

    def _launch(self) -> None:
        with open(self.out_file, "ab") as out:
            self.proc = subprocess.Popen(
                [self.exe, "-c", str(self.conf_file)],
                stdin=subprocess.DEVNULL,
                stdout=out,
                stderr=subprocess.STDOUT,
                cwd=self.dir,
            )

    @property
    def running(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def wait_ready(self) -> None:
        """Until a paho client gets a CONNACK (anonymous: refused, which is an answer) from the
        plain listener, and the TLS one accepts a TCP connection; bounded."""
        deadline = time.monotonic() + self.ready_timeout_s
        while time.monotonic() < deadline:
            if self.proc is not None and self.proc.poll() is not None:
                raise AssertionError(
                    f"mosquitto exited with {self.proc.returncode}\n{self.log_tail()}"
                )
            # a short try each time: the port's listener may be another process, not ours
            if _connack(self.port, min(deadline, time.monotonic() + 0.5)) and all(
                p is None or _tcp_open(p) for p in (self.ws_port, self.tls_port, self.wss_port)
            ):
                return
            time.sleep(0.02)
        raise AssertionError(
            f"mosquitto not ready within {self.ready_timeout_s} s\n{self.log_tail()}"
        )

    def stop(self, timeout_s: float = 5.0) -> int | None:
        """SIGTERM and wait; the exit code (None if it was not running)."""
        return self._end(signal.SIGTERM, timeout_s)

    def kill(self, timeout_s: float = 5.0) -> int | None:
        """SIGKILL and wait."""
        return self._end(signal.SIGKILL, timeout_s)

    def _end(self, sig: signal.Signals, timeout_s: float) -> int | None:
        if not self.running:
            return None
        assert self.proc is not None
        self.proc.send_signal(sig)
        try:
            return self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(timeout=timeout_s)
            raise AssertionError(f"mosquitto ignored {sig.name}\n{self.log_tail()}") from None

    def restart(self) -> Broker:
        """Stop (if running) and start again on the same port(s): clients can reconnect."""
        self.stop()
        return self.start()

    def __enter__(self) -> Broker:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.kill()


def _tcp_open(port: int) -> bool:
    try:
        with socket.create_connection((HOST, port), timeout=0.5):
            return True
    except OSError:
        return False


def _connack(port: int, deadline: float) -> bool:
    got = threading.Event()
    c = mqtt.Client(CallbackAPIVersion.VERSION2, client_id=f"probe-{uuid.uuid4().hex[:8]}")
    c.on_connect = lambda *_: got.set()
    try:
        c.connect(HOST, port, keepalive=5)
    except OSError:
        return False
    try:
        while not got.is_set() and time.monotonic() < deadline:
            if c.loop(timeout=0.05) not in (mqtt.MQTT_ERR_SUCCESS, mqtt.MQTT_ERR_AGAIN):
                break
        return got.is_set()
    finally:
        sock = c.socket()
        if sock is not None:
            sock.close()


@dataclass(frozen=True)
class Message:
    topic: str
    payload: bytes
    qos: int
    retain: bool


class Peer:
    """A plain paho client of the broker (no mower_ctl code): every message it receives is
    kept; ``expect`` waits for one, ``absent`` checks that none came. ``tls``: the TLS listener,
    trusting ``ca_file`` (the broker's test CA by default; None: the system's CAs)."""

    _DEFAULT_CA = object()

    def __init__(
        self,
        broker: Broker,
        user: str | None,
        *,
        password: str | None = None,
        protocol: int = mqtt.MQTTv311,
        tls: bool = False,
        ca_file: Path | None | object = _DEFAULT_CA,
        client_cert: bool = False,
        will: tuple[str, str] | None = None,
        reconnect: bool = False,
    ) -> None:
        self.broker = broker
        self.user = user
        self.port = broker.tls_port if tls else broker.port
        self.protocol = protocol
        self.client = mqtt.Client(
            CallbackAPIVersion.VERSION2,
            client_id=f"{user or 'anon'}-{uuid.uuid4().hex[:8]}",
            protocol=protocol,
            reconnect_on_failure=reconnect,
        )
        if user is not None:
            pw = password if password is not None else broker.password(user)
            self.client.username_pw_set(user, pw)
        if tls:
            ca = broker.ca_file if ca_file is Peer._DEFAULT_CA else ca_file
            cert = (broker.ca.client_cert, broker.ca.client_key) if client_cert else (None, None)
            self.client.tls_set(ca_certs=ca, certfile=cert[0], keyfile=cert[1])
        if will is not None:
            self.client.will_set(will[0], will[1], qos=1, retain=True)
        self.client.reconnect_delay_set(min_delay=0.1, max_delay=0.5)  # type: ignore[arg-type]
        self._cond = threading.Condition()
        self.messages: list[Message] = []
        self.connacks: list[ReasonCode] = []
        self.disconnects: list[ReasonCode] = []
        self._acks: dict[int, object] = {}
        c = self.client
        c.on_connect = self._on_connect
        c.on_disconnect = self._on_disconnect
        c.on_message = self._on_message
        c.on_subscribe = self._on_subscribe
        c.on_publish = self._on_publish

    # ---- callbacks (paho's network thread) ----
    def _record(self, what: list, item: object) -> None:
        with self._cond:
            what.append(item)
            self._cond.notify_all()

    def _on_connect(self, _c, _u, _flags, rc, _props) -> None:
        self._record(self.connacks, rc)

    def _on_disconnect(self, _c, _u, _flags, rc, _props) -> None:
        self._record(self.disconnects, rc)

    def _on_message(self, _c, _u, m) -> None:
        self._record(self.messages, Message(m.topic, m.payload, m.qos, bool(m.retain)))

    def _ack(self, mid: int, result: object) -> None:
        with self._cond:
            self._acks[mid] = result
            self._cond.notify_all()

    def _on_subscribe(self, _c, _u, mid, rcs, _props) -> None:
        self._ack(mid, list(rcs))

    def _on_publish(self, _c, _u, mid, rc, _props) -> None:
        self._ack(mid, rc)

    def _wait(self, pred, timeout_s: float, what: str):
        with self._cond:
            if not self._cond.wait_for(pred, timeout=timeout_s):
                raise AssertionError(
                    f"{self.user}: no {what} within {timeout_s} s; got {self.messages!r}\n"
                    f"{self.broker.log_tail()}"
                )
            return pred()

    # ---- use ----
    def connect(self, timeout_s: float = 3.0) -> ReasonCode:
        """Connect, wait for the CONNACK, return its reason code (a refusal too)."""
        n = len(self.connacks)
        self.start()
        return self.wait_connected(n + 1, timeout_s)

    def start(self) -> None:
        """Open the connection and start paho's network thread; waits for nothing more."""
        self.client.connect(HOST, self.port, keepalive=10)
        self.client.loop_start()

    def wait_connected(self, count: int, timeout_s: float = 3.0) -> ReasonCode:
        """Until the ``count``-th CONNACK (reconnects count), whose reason code it returns."""
        return self._nth(self.connacks, count, timeout_s, "CONNACK")

    def wait_disconnected(self, count: int, timeout_s: float = 3.0) -> ReasonCode:
        """Until the ``count``-th loss of the connection, whose reason code it returns."""
        return self._nth(self.disconnects, count, timeout_s, "disconnection")

    def _nth(self, events: list, count: int, timeout_s: float, what: str):
        return self._wait(
            lambda: events[count - 1] if len(events) >= count else None,
            timeout_s,
            f"{what} number {count}",
        )

    def subscribe(self, topic: str, qos: int = 1, timeout_s: float = 3.0) -> ReasonCode:
        """Subscribe and wait for the SUBACK: the granted QoS or the refusal."""
        result, mid = self.client.subscribe(topic, qos=qos)
        assert result == mqtt.MQTT_ERR_SUCCESS, result
        return self._wait(lambda: self._acks.get(mid), timeout_s, f"SUBACK for {topic}")[0]

    def publish(
        self, topic: str, payload: str | bytes, qos: int = 1, retain: bool = False,
        timeout_s: float = 3.0,
    ) -> ReasonCode | None:  # fmt: skip
        """Publish; with QoS 1 wait for the PUBACK and return its reason code."""
        info = self.client.publish(topic, payload, qos=qos, retain=retain)
        assert info.rc == mqtt.MQTT_ERR_SUCCESS, info.rc
        if qos == 0:
            return None
        return self._wait(lambda: self._acks.get(info.mid), timeout_s, f"PUBACK for {topic}")

    def _matching(self, topic: str, payload: bytes | None) -> list[Message]:
        return [
            m for m in self.messages
            if m.topic == topic and (payload is None or m.payload == payload)
        ]  # fmt: skip

    def expect(
        self, topic: str, payload: str | bytes | None = None, timeout_s: float = 3.0
    ) -> Message:
        """The first message received on ``topic`` (with this payload, if given); waits."""
        want = payload.encode() if isinstance(payload, str) else payload
        what = f"message on {topic}" + ("" if want is None else f" = {want!r}")
        return self._wait(lambda: next(iter(self._matching(topic, want)), None), timeout_s, what)

    def absent(self, topic: str, payload: str | bytes | None = None, within_s: float = 0.3) -> None:
        """Nothing on ``topic`` (with this payload) has come, nor comes within ``within_s``."""
        want = payload.encode() if isinstance(payload, str) else payload
        with self._cond:
            self._cond.wait_for(lambda: self._matching(topic, want), timeout=within_s)
            got = self._matching(topic, want)
        assert not got, f"{self.user} received {got!r}\n{self.broker.log_tail()}"

    def close(self) -> None:
        self.client.disconnect()
        self.client.loop_stop()

    def __enter__(self) -> Peer:
        rc = self.connect()
        assert not rc.is_failure, f"{self.user} refused: {rc}\n{self.broker.log_tail()}"
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def tls_refusal(broker: Broker, user: str, ca_file: Path | None) -> ssl.SSLError | None:
    """Connect over TLS with ``ca_file`` (None: the system's CAs); the TLS error, or None."""
    peer = Peer(broker, user, tls=True, ca_file=ca_file)
    try:
        peer.client.connect(HOST, broker.tls_port, keepalive=10)
    except ssl.SSLError as e:
        return e
    peer.close()
    return None
