"""Section ``web``: the operator's page (``mower-ctl web``, docs/operator.md).

Example (vehicle, phones on the LAN reaching it at 192.168.10.2)::

    web:
      bind_address: 192.168.10.2
      port: 8443
      cert_file: /etc/mower-ctl/web.crt          # https: then the page talks wss
      key_file: /etc/mower-ctl/web.key
      broker_ws_url: wss://192.168.10.2:9443/    # the broker's WebSockets listener

The server only serves the page's own files and ``config.json`` (this section's broker URL
and ``operator.robot_id``); the page then talks to the broker, with the account the person
logs in with. No password passes through this server.
"""

from __future__ import annotations

import ipaddress
from dataclasses import dataclass
from urllib.parse import urlsplit

from mower_base.params import param

WS_SCHEMES = ("ws", "wss")


@dataclass(frozen=True, slots=True)
class WebConfig:
    bind_address: str = param(
        "127.0.0.1", doc="the page's server listens on this address (an IP of this computer)"
    )
    port: int = param(8080, ge=1, le=65535, doc="and this TCP port")
    broker_ws_url: str = param(
        "",
        doc="ws://HOST:PORT/ or wss://...: the broker's WebSockets listener as a browser "
        "reaches it; empty: the page's own host, port 9001 (wss on 9443 when served https)",
    )
    cert_file: str = param("", doc="https: the page's certificate chain (empty: plain http)")
    key_file: str = param("", doc="https: its key")

    def __post_init__(self) -> None:
        try:
            ipaddress.ip_address(self.bind_address)
        except ValueError:
            raise ValueError(
                f"bind_address: an IP address of this computer (got {self.bind_address!r})"
            ) from None
        if self.broker_ws_url:
            u = urlsplit(self.broker_ws_url)
            if u.scheme not in WS_SCHEMES or not u.hostname or u.username or u.password:
                raise ValueError(
                    f"broker_ws_url: ws://HOST:PORT/ or wss://HOST:PORT/, no account "
                    f"(got {self.broker_ws_url!r})"
                )
        if bool(self.cert_file) != bool(self.key_file):
            raise ValueError("cert_file and key_file: give both or neither")
