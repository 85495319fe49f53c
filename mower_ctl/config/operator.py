"""Section ``operator``: the MQTT broker the robot reports to and takes commands from.

Example (vehicle)::

    operator:
      broker_url: mqtts://mower1@192.168.1.10:8883   # the account is the robot's id
      password_file: /etc/mower-ctl/mqtt-password      # mode 0600, never in this file
      ca_file: /etc/mower-ctl/broker-ca.pem
      robot_id: mower1
      link_policy: pause                               # supervised: pause without a broker

No broker (``broker_url`` empty, the default): no operator link; the robot then starts only
with ``mission.autostart``. The password comes from ``password_file`` or, when that is empty,
from the file named by the environment variable ``MOWER_MQTT_PASSWORD_FILE``; it never
appears in a configuration file or on a command line.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from mower_base.params import account_url, param, read_secret

PASSWORD_FILE_ENV = "MOWER_MQTT_PASSWORD_FILE"
ROBOT_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]{0,31}")
SCHEMES = {"mqtt": 1883, "mqtts": 8883}


@dataclass(frozen=True, slots=True)
class BrokerUrl:
    host: str
    port: int
    username: str
    tls: bool

    def __str__(self) -> str:
        scheme = "mqtts" if self.tls else "mqtt"
        user = f"{self.username}@" if self.username else ""
        return f"{scheme}://{user}{self.host}:{self.port}"


def parse_broker_url(url: str) -> BrokerUrl:
    """``mqtt://USER@HOST:PORT`` or ``mqtts://USER@HOST:PORT`` (the port defaults to 1883 and
    8883); ValueError naming what is wrong. A password in the URL is refused: it would sit in
    a file, a command line, a process list."""
    u = account_url(url, SCHEMES, "mqtt://USER@HOST:PORT", "operator.password_file")
    if u.path not in ("", "/") or u.extra:
        raise ValueError(f"only mqtt[s]://USER@HOST:PORT (got {url!r})")
    return BrokerUrl(u.host, u.port, u.username, u.scheme == "mqtts")


def read_password(password_file: str) -> str:
    """The password from ``password_file`` or the file ``MOWER_MQTT_PASSWORD_FILE`` names
    ("" when neither is given); OSError when the named file cannot be read."""
    return read_secret(password_file, PASSWORD_FILE_ENV)


@dataclass(frozen=True, slots=True)
class OperatorConfig:
    broker_url: str = param("", doc="mqtt://USER@HOST:PORT or mqtts://...; empty: no broker")
    robot_id: str = param("mower1", doc="topics mower/<robot_id>/...; letters, digits, _ -")
    password_file: str = param("", doc=f"the account's password (else ${PASSWORD_FILE_ENV})")
    ca_file: str = param("", doc="mqtts: the CA that signed the broker (empty: the system's)")
    cert_file: str = param("", doc="mqtts: this robot's client certificate (optional)")
    key_file: str = param("", doc="mqtts: its key")
    keepalive_s: int = param(
        10, ge=5, le=300, doc="MQTT keep-alive: the broker sends the will after 1.5x silent"
    )
    state_rate_hz: float = param(5.0, ge=0.1, le=5.0, doc="state published at most this often")
    link_policy: str = param(
        "continue",
        choices=("continue", "pause"),
        doc="without a broker for link_timeout_s: continue (unattended) or pause (supervised)",
    )
    link_timeout_s: float = param(10.0, gt=0, le=3600, doc="for link_policy pause")
    discovery: bool = param(True, doc="publish Home Assistant MQTT discovery (retained)")
    discovery_prefix: str = param("homeassistant", doc="Home Assistant's discovery prefix")
    command_queue: int = param(16, ge=1, le=1000, doc="commands waiting for a tick at most")

    def __post_init__(self) -> None:
        if not ROBOT_ID.fullmatch(self.robot_id):
            raise ValueError(
                f"robot_id: 1 to 32 letters, digits, _ or -, starting with a letter or a "
                f"digit (got {self.robot_id!r})"
            )
        if self.broker_url:
            try:
                parse_broker_url(self.broker_url)
            except ValueError as exc:
                raise ValueError(f"broker_url: {exc}") from None
        if not self.discovery_prefix or set(self.discovery_prefix) & set("/+#"):
            raise ValueError(f"discovery_prefix: one topic level (got {self.discovery_prefix!r})")
        if bool(self.cert_file) != bool(self.key_file):
            raise ValueError("cert_file and key_file: give both or neither")

    @property
    def broker(self) -> BrokerUrl | None:
        return parse_broker_url(self.broker_url) if self.broker_url else None
