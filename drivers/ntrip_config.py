"""Section ``ntrip``: the caster the RTK corrections come from (drivers/ntrip.py's client).

Example (vehicle)::

    ntrip:
      url: ntrip://mower1@caster.example.net:2101/MOUNT1   # user, caster, mountpoint
      password_file: /etc/mower-ctl/ntrip-password          # mode 0600, never in this file
      gga_period_s: 10                                      # VRS casters need the position

No caster (``url`` empty, the default): no client, and no correction age is judged (the
receiver may take its corrections another way, a radio on its second port). The password
comes from ``password_file`` or, when that is empty, from the file named by the environment
variable ``MOWER_NTRIP_PASSWORD_FILE``; it never appears in a configuration file or on a
command line. Pure: the controller's supervisor reads ``max_correction_age_s``.
"""

from __future__ import annotations

from dataclasses import dataclass

from mower_base.params import account_url, param, read_secret

PASSWORD_FILE_ENV = "MOWER_NTRIP_PASSWORD_FILE"
DEFAULT_PORT = 2101  # the port IANA registered for NTRIP
FORM = "ntrip://USER@HOST:PORT/MOUNT"


@dataclass(frozen=True, slots=True)
class CasterUrl:
    host: str
    port: int
    username: str
    mountpoint: str

    def __str__(self) -> str:
        user = f"{self.username}@" if self.username else ""
        return f"ntrip://{user}{self.host}:{self.port}/{self.mountpoint}"


def parse_caster_url(url: str) -> CasterUrl:
    """``ntrip://USER@HOST:PORT/MOUNT`` (the port defaults to 2101, the user may be empty);
    ValueError naming what is wrong. A password in the URL is refused: it would sit in a
    file, a command line, a process list."""
    u = account_url(url, {"ntrip": DEFAULT_PORT}, FORM, "ntrip.password_file")
    mount = u.path[1:] if u.path.startswith("/") else u.path
    if not mount or "/" in mount or u.extra:
        raise ValueError(f"one mountpoint after the host: {FORM} ({url!r})")
    if any(c <= " " or c > "~" for c in mount):
        raise ValueError(f"the mountpoint must be printable ASCII without spaces ({mount!r})")
    return CasterUrl(u.host, u.port, u.username, mount)


def read_password(password_file: str) -> str:
    """The password from ``password_file`` or the file ``MOWER_NTRIP_PASSWORD_FILE`` names
    ("" when neither is given); OSError when the named file cannot be read."""
    return read_secret(password_file, PASSWORD_FILE_ENV)


@dataclass(frozen=True, slots=True)
class NtripConfig:
    url: str = param("", doc="ntrip://USER@HOST:PORT/MOUNT; empty: no NTRIP client")
    password_file: str = param("", doc=f"the caster account's password (else ${PASSWORD_FILE_ENV})")
    version: int = param(2, choices=(1, 2), doc="NTRIP 1 (HTTP/1.0, ICY) or 2 (HTTP/1.1)")
    gga_period_s: float = param(
        10.0, ge=0, le=600, doc="send the receiver's newest GGA this often (VRS); 0: never"
    )
    connect_timeout_s: float = param(5.0, gt=0, le=60, doc="TCP connect and answer")
    read_timeout_s: float = param(
        5.0, gt=0, le=120, doc="no byte (or no good RTCM frame) this long: reconnect"
    )
    backoff_min_s: float = param(1.0, gt=0, le=60, doc="first wait before a reconnect")
    backoff_max_s: float = param(30.0, gt=0, le=600, doc="waits double up to this")
    max_correction_age_s: float = param(
        5.0, gt=0, le=60, doc="corrections older than this: degraded (slow, blade off)"
    )
    queue_frames: int = param(64, ge=1, le=10000, doc="frames waiting for a tick at most")

    def __post_init__(self) -> None:
        if self.url:
            try:
                parse_caster_url(self.url)
            except ValueError as exc:
                raise ValueError(f"url: {exc}") from None
        if self.backoff_max_s < self.backoff_min_s:
            raise ValueError("backoff_max_s must be at least backoff_min_s")

    @property
    def caster(self) -> CasterUrl | None:
        return parse_caster_url(self.url) if self.url else None
