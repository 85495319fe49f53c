"""NMEA 0183 stream codec: bytes from a GNSS receiver -> GnssFix / GnssHeading / GnssVelocity.

Pure (no I/O). ``NmeaStream.feed(data, stamp_s)`` accepts arbitrary chunks and never raises on
receiver input. Framing rules (documented because the log tests count against them):

* A sentence starts at ``$`` or ``!``. It ends at CR, LF or NUL, at the next ``$``/``!``
  (run-together sentences; a ``$$`` prefix becomes an empty candidate that is dropped), or
  right after the two characters that follow ``*`` (the checksum). Bytes outside a sentence
  are counted as ``noise_bytes``.
* A candidate longer than ``max_len`` bytes is rejected as ``too_long``.
* Rejects, by reason: ``non_ascii`` (a byte outside 0x20..0x7E), ``no_checksum`` (when
  ``require_checksum``), ``malformed_checksum`` (``*`` not followed by two hex digits),
  ``bad_checksum``, ``bad_address``, ``bad_fields`` (a sentence type we decode whose fields
  do not parse), ``implausible_<field>`` (they parse, but a value is physically impossible:
  see Plausibility below), ``too_long``.
* Sentence types we do not decode are counted in ``stats.sentences`` and ``stats.ignored``.

Messages:

* GGA -> :class:`GnssFix` only when it carries a position: quality >= 1 and non-empty
  latitude/longitude. Quality 0, an empty quality or an empty position produce **no message**
  and count in ``stats.no_fix`` (pynmea2 turns empty lat/lon into 0.0: never trust it).
  ``alt_m`` is the ellipsoidal height (MSL altitude + geoid separation when given, else MSL;
  NaN when absent). Sigmas come from the latest GST whose UTC time is within
  ``gst_max_age_s`` of the GGA's (NaN otherwise, or when the GST fields are empty).
* HDT, THS, ``$KSXT`` -> :class:`GnssHeading` (degrees clockwise from true north). An empty
  HDT heading, THS mode other than ``A`` and KSXT heading quality other than 3 (fixed
  baseline, as ArduPilot reads it) give ``valid=False`` with a NaN heading.
* RMC (status ``A``, mode not ``N``) and VTG (mode not ``N``) -> :class:`GnssVelocity` in m/s.

Addresses (NMEA 0183): an approved sentence's address is a 2-character talker and a 3-character
type; a proprietary one is ``P``, a 3-letter manufacturer code and whatever the manufacturer
appends, of any length (ST's ``$PSTMVER``, ``$PSTMCPU`` and longer): proprietary sentences are
never decoded (``$PGRMC`` is Garmin's, not an RMC) and count in ``ignored``.
Other addresses of 2 to 10 upper-case letters and digits (``$KSXT``, Unicore's ``$GYOACC``)
are accepted; anything else is ``bad_address``.

Plausibility: every field we read is checked against the physical limits below (module
constants; NaN and infinity are outside every range). What happens depends on the field:

* **The message is dropped** (``rejects["implausible_<field>"]``) when the field is what the
  message carries or what the fusion uses: GGA ``quality``, ``position`` (latitude beyond 90 deg,
  longitude beyond 180 deg), ``altitude`` (MSL) and ``geoid_separation`` (the fusion's ECEF
  step uses their sum: 1e12 m moves the horizontal position thousands of km); GST
  ``sigma`` (any of the latitude, longitude and altitude sigmas negative or above the limit;
  0.0 counts as not given) and GST ``time``: the GST is dropped and the stored one forgotten,
  so the next GGA carries no sigmas and the fusion falls back to its sigma by fix quality;
  RMC/VTG ``speed``; HDT/THS/KSXT ``heading`` (when the sentence says it is valid).
* **The field is cleared** (``cleared["<field>"]``, the message kept) when it only describes
  the message and nothing downstream relies on it: GGA ``num_sats`` (to 0, as an empty field),
  ``hdop`` (0.0 is "unknown": NaN, not counted), ``diff_age`` (to NaN) and ``time`` (NaN: no GST
  is merged into that fix); RMC/VTG ``course`` (NaN, as a receiver reports it standing still);
  KSXT ``pitch`` (NaN).

Fields we do not read (RMC position, date and time, VTG magnetic course, GST rms and error
ellipse, KSXT position, track, speed and roll) are not checked: they reach nothing. The
ranges are inclusive; an empty field is "not given" (NaN), never implausible.
"""

from __future__ import annotations

import decimal
import logging
import math
import re
from collections import Counter
from dataclasses import dataclass, field

import pynmea2

from mower_base.messages import GnssFix, GnssHeading, GnssVelocity

log = logging.getLogger(__name__)

KNOT_MPS = 1852.0 / 3600.0
KMH_MPS = 1.0 / 3.6

# ---------------------------------------------------------------- physical limits
# Civil receivers stop reporting at 1000 knots (515 m/s): the COCOM export limit every
# commercial GNSS receiver implements. A mower is far slower; this bounds any receiver.
SPEED_MAX_MPS = 515.0
# Antenna height above mean sea level of a vehicle on the ground: the lowest dry land (the
# Dead Sea shore) is about -430 m, the highest (Mount Everest) 8849 m; the margin covers the
# height error of an autonomous fix (tens of metres).
ALT_MSL_MIN_M = -1000.0
ALT_MSL_MAX_M = 9000.0
# The geoid separation (EGM96/EGM2008 undulation) lies between about -107 m (south of India)
# and +86 m (New Guinea).
GEOID_SEP_ABS_MAX_M = 120.0
# Satellites used in the fix: fewer than 200 navigation satellites are in orbit (GPS 31,
# GLONASS 24, Galileo ~28, BeiDou ~45, plus QZSS, NavIC and SBAS), all constellations counted.
NUM_SATS_MAX = 200
# HDOP: a ratio >= 0 (0.0 is how receivers print "unknown"); receivers clamp it at 99.9 or
# 99.99 when the geometry is useless (the gpsd logs' no-fix GGAs), so above 100 it is no DOP.
HDOP_MAX = 100.0
# Age of differential corrections: receivers fall back to a lower fix quality within minutes
# (u-blox's DGNSS timeout is at most 255 s); an hour bounds every receiver's report.
DIFF_AGE_MAX_S = 3600.0
# GST 1-sigma errors: >= 0 (0.0 is a small sigma rounded by the receiver's print resolution,
# SkyTraq prints one decimal: it counts as not given), and an error wider than the Earth (mean
# radius 6371 km) locates nothing. The bound also keeps sigma**2 finite for the fusion.
SIGMA_MAX_M = 6.371e6
# Headings and courses: degrees from true north, 0..360 (360 is accepted as north).
ANGLE_MAX_DEG = 360.0
# KSXT pitch of the antenna baseline: a vehicle's pitch lies within -90..90 deg.
PITCH_ABS_MAX_DEG = 90.0

GnssMessage = GnssFix | GnssHeading | GnssVelocity

_START_RE = re.compile(rb"[$!]")
_END_RE = re.compile(rb"[\r\n\x00$!*]")
_HEX = frozenset(b"0123456789ABCDEFabcdef")
_PRINTABLE_RE = re.compile(rb"[^\x20-\x7e]")
_ADDRESS_RE = re.compile(r"[A-Z0-9]{2,10}|P[A-Z]{3}[A-Z0-9]*")  # see the module docstring
_UTC_RE = re.compile(r"(\d\d)(\d\d)(\d\d(?:\.\d*)?)")  # hhmmss[.sss]


class _Implausible(ValueError):
    """A field outside its physical range: the sentence gives no message."""

    def __init__(self, what: str, text: str) -> None:
        super().__init__(f"{what} {text!r} outside its physical range")
        self.what = what


# pynmea2 raises these on malformed fields (ParseError subclasses ValueError;
# decimal.InvalidOperation is an ArithmeticError, raised by Decimal fields like HDT heading).
_FIELD_ERRORS = (
    pynmea2.ParseError,
    ValueError,
    AttributeError,
    IndexError,
    TypeError,
    decimal.InvalidOperation,
)


def checksum(body: str) -> int:
    """XOR of the characters between ``$`` and ``*``."""
    c = 0
    for b in body.encode("ascii"):
        c ^= b
    return c


def frame(body: str) -> bytes:
    """``$body*HH\\r\\n`` with the correct checksum."""
    return f"${body}*{checksum(body):02X}\r\n".encode("ascii")


@dataclass
class NmeaStats:
    """Counters of one stream (mutable; read them, do not write)."""

    sentences: Counter[str] = field(default_factory=Counter)  # checksum-valid, by address
    rejects: Counter[str] = field(default_factory=Counter)  # by reason
    fixes: Counter[int] = field(default_factory=Counter)  # emitted GnssFix by GGA quality
    no_fix: int = 0  # GGA without a position (quality 0/empty, or empty lat/lon)
    headings: Counter[str] = field(default_factory=Counter)  # valid, by source
    headings_invalid: Counter[str] = field(default_factory=Counter)
    velocities: Counter[str] = field(default_factory=Counter)
    cleared: Counter[str] = field(default_factory=Counter)  # implausible fields set to unknown
    ignored: int = 0  # valid sentences of types we do not decode (all proprietary ones)
    noise_bytes: int = 0

    def as_counters(self) -> dict[str, int]:
        out: dict[str, int] = {
            "sentences": sum(self.sentences.values()),
            "rejects": sum(self.rejects.values()),
            "fixes": sum(self.fixes.values()),
            "no_fix": self.no_fix,
            "headings": sum(self.headings.values()),
            "headings_invalid": sum(self.headings_invalid.values()),
            "velocities": sum(self.velocities.values()),
            "cleared": sum(self.cleared.values()),
            "ignored": self.ignored,
            "noise_bytes": self.noise_bytes,
        }
        for reason, n in self.rejects.items():
            out[f"reject_{reason}"] = n
        for what, n in self.cleared.items():
            out[f"cleared_{what}"] = n
        return out


def _tod_s(hhmmss: str) -> float:
    """UTC time of day in seconds from ``hhmmss[.ss]``; NaN when empty.

    Raises :class:`_Implausible` ("time") unless hh < 24, mm < 60 and ss < 61 (a leap second)."""
    if not hhmmss:
        return math.nan
    m = _UTC_RE.fullmatch(hhmmss)
    if m is None:
        raise _Implausible("time", hhmmss)
    h, mi, sec = int(m[1]), int(m[2]), float(m[3])
    if h > 23 or mi > 59 or sec >= 61.0:
        raise _Implausible("time", hhmmss)
    return h * 3600.0 + mi * 60.0 + sec


def _ranged(text: str, lo: float, hi: float, what: str, scale: float = 1.0) -> float:
    """``float(text) * scale`` within ``[lo, hi]``; NaN when the field is empty.

    A field that is not a number raises ValueError (bad_fields); a number outside the range,
    NaN and infinity included, raises :class:`_Implausible`."""
    if not text:
        return math.nan
    v = float(text) * scale
    if not lo <= v <= hi:
        raise _Implausible(what, text)
    return v


def _dm_to_deg(dm: str, hemi: str, neg: str) -> float:
    """``ddmm.mmmm`` / ``dddmm.mmmm`` -> signed degrees (ValueError when malformed)."""
    dot = dm.find(".")
    head = dm if dot < 0 else dm[:dot]
    if len(head) < 3 or not head.isdigit():
        raise ValueError(f"bad coordinate {dm!r}")
    deg = int(head[:-2])
    minutes = float(dm[len(head) - 2 :])
    if not 0.0 <= minutes < 60.0:
        raise ValueError(f"bad minutes {dm!r}")
    v = deg + minutes / 60.0
    if hemi == neg:
        return -v
    if hemi not in ("N", "S", "E", "W"):
        raise ValueError(f"bad hemisphere {hemi!r}")
    return v


class NmeaStream:
    """Incremental NMEA decoder. ``feed`` returns the messages completed by ``data``."""

    def __init__(
        self,
        require_checksum: bool = True,
        max_len: int = 255,
        gst_max_age_s: float = 1.5,
    ) -> None:
        self.require_checksum = require_checksum
        self.max_len = max_len
        self.gst_max_age_s = gst_max_age_s
        self.stats = NmeaStats()
        self._buf = b""
        self._gst: tuple[float, float, float, float] | None = None  # tod, lat, lon, alt sigma

    # ------------------------------------------------------------ framing

    def feed(self, data: bytes, stamp_s: float = 0.0) -> list[GnssMessage]:
        buf = self._buf + bytes(data)
        out: list[GnssMessage] = []
        pos = 0
        n = len(buf)
        max_len = self.max_len
        while pos < n:
            m = _START_RE.search(buf, pos)
            if m is None:
                self._noise(buf, pos, n)
                pos = n
                break
            start = m.start()
            if start > pos:
                self._noise(buf, pos, start)
            limit = min(n, start + 1 + max_len)
            e = _END_RE.search(buf, start + 1, limit)
            if e is None:
                if n - start > max_len:
                    self.stats.rejects["too_long"] += 1
                    pos = start + 1
                    continue
                pos = start  # incomplete: keep for the next chunk
                break
            end = e.start()
            if buf[end] == 0x2A:  # '*': the checksum's two characters follow
                if end + 3 > n:
                    pos = start
                    break
                if buf[end + 1] in _HEX and buf[end + 2] in _HEX:
                    cand_end = end + 3
                    if cand_end - start > max_len:
                        self.stats.rejects["too_long"] += 1
                    else:
                        self._sentence(buf[start:cand_end], stamp_s, out)
                    pos = cand_end
                else:
                    self.stats.rejects["malformed_checksum"] += 1
                    pos = end + 1
                continue
            if end - start > 1:  # a lone '$' (from '$$') is dropped silently
                self._sentence(buf[start:end], stamp_s, out)
            pos = end
        self._buf = buf[pos:]
        return out

    def _noise(self, buf: bytes, a: int, b: int) -> None:
        # Line ends between sentences are not noise.
        self.stats.noise_bytes += b - a - buf.count(b"\r", a, b) - buf.count(b"\n", a, b)

    # ------------------------------------------------------------ one sentence

    def _sentence(self, raw: bytes, stamp_s: float, out: list[GnssMessage]) -> None:
        st = self.stats
        if _PRINTABLE_RE.search(raw):
            st.rejects["non_ascii"] += 1
            return
        text = raw.decode("ascii")
        star = text.find("*")
        if star < 0:
            if self.require_checksum:
                st.rejects["no_checksum"] += 1
                return
            body = text[1:]
        else:
            body = text[1:star]
            if int(text[star + 1 : star + 3], 16) != checksum(body):
                st.rejects["bad_checksum"] += 1
                return
        fields = body.split(",")
        address = fields[0]
        if not _ADDRESS_RE.fullmatch(address):
            st.rejects["bad_address"] += 1
            return
        st.sentences[address] += 1
        kind = address[2:] if len(address) == 5 else address
        # No talker starts with P: a proprietary sentence ($PGRMC) is never a standard one.
        handler = None if address[0] == "P" else self._HANDLERS.get(kind)
        if handler is None:
            st.ignored += 1
            return
        try:
            msg = handler(self, body, fields, stamp_s)
        except _Implausible as exc:
            st.rejects[f"implausible_{exc.what}"] += 1
            log.debug("implausible field in %s: %s", address, exc)
            return
        except _FIELD_ERRORS as exc:
            st.rejects["bad_fields"] += 1
            log.debug("bad fields in %s: %s", address, exc)
            return
        if msg is not None:
            out.append(msg)

    # ------------------------------------------------------------ handlers

    def _cleared(self, what: str, text: str, lo: float, hi: float) -> float:
        """A field only described, not used: outside ``[lo, hi]`` it is counted and NaN."""
        try:
            return _ranged(text, lo, hi, what)
        except _Implausible:
            self.stats.cleared[what] += 1
            return math.nan

    def _gga(self, body: str, fields: list[str], stamp_s: float) -> GnssFix | None:
        s = pynmea2.parse(body, check=False)
        d = s.data
        if len(d) < 9:
            raise ValueError("GGA too short")
        if not d[5].strip():
            self.stats.no_fix += 1
            return None
        quality = int(s.gps_qual)
        if quality < 0 or quality > 9:
            raise _Implausible("quality", d[5])
        if quality == 0 or not s.lat or not s.lon or not s.lat_dir or not s.lon_dir:
            self.stats.no_fix += 1
            return None
        lat = _dm_to_deg(s.lat, s.lat_dir, "S")
        lon = _dm_to_deg(s.lon, s.lon_dir, "W")
        if abs(lat) > 90.0 or abs(lon) > 180.0:
            raise _Implausible("position", f"{s.lat}{s.lat_dir} {s.lon}{s.lon_dir}")
        # Dropped when implausible: the fusion's ECEF step uses the sum.
        alt = _ranged(d[8], ALT_MSL_MIN_M, ALT_MSL_MAX_M, "altitude")
        sep = (
            _ranged(d[10], -GEOID_SEP_ABS_MAX_M, GEOID_SEP_ABS_MAX_M, "geoid_separation")
            if len(d) > 10
            else math.nan
        )
        if math.isfinite(sep):
            alt += sep
        # Cleared when implausible: only described, nothing downstream relies on them.
        sats = int(d[6]) if d[6] else 0  # not an integer: bad_fields
        if not 0 <= sats <= NUM_SATS_MAX:
            self.stats.cleared["num_sats"] += 1
            sats = 0
        hdop = self._cleared("hdop", d[7], 0.0, HDOP_MAX)
        if hdop == 0.0:
            hdop = math.nan
        age = self._cleared("diff_age", d[12], 0.0, DIFF_AGE_MAX_S) if len(d) > 12 else math.nan
        sig = (math.nan, math.nan, math.nan)
        try:
            tod = _tod_s(d[0])
        except _Implausible:
            self.stats.cleared["time"] += 1
            tod = math.nan
        if self._gst is not None and math.isfinite(tod):
            dt = abs(tod - self._gst[0])
            dt = min(dt, 86400.0 - dt)
            if dt <= self.gst_max_age_s:
                sig = self._gst[1:]
        self.stats.fixes[quality] += 1
        return GnssFix(
            stamp_s=stamp_s,
            lat_deg=lat,
            lon_deg=lon,
            alt_m=alt,
            quality=quality,
            num_sats=sats,
            hdop=hdop,
            age_s=age,
            sigma_lat_m=sig[0],
            sigma_lon_m=sig[1],
            sigma_alt_m=sig[2],
            talker=fields[0][:2],
        )

    def _gst_(self, body: str, fields: list[str], stamp_s: float) -> None:
        s = pynmea2.parse(body, check=False)
        d = s.data
        if len(d) < 8:
            raise ValueError("GST too short")
        self._gst = None  # a GST that fails below leaves no older one to merge
        tod = _tod_s(d[0])

        def sigma(txt: str) -> float:
            v = _ranged(txt, 0.0, SIGMA_MAX_M, "sigma")
            return v if v > 0.0 else math.nan  # 0.0: rounded by the print resolution

        self._gst = (tod, sigma(d[5]), sigma(d[6]), sigma(d[7]))
        return None

    def _rmc(self, body: str, fields: list[str], stamp_s: float) -> GnssVelocity | None:
        s = pynmea2.parse(body, check=False)
        d = s.data
        # pynmea2's is_valid is wrong for NMEA 4.10 nav status: read the status field.
        if len(d) < 8 or s.status != "A" or not d[6]:
            return None
        mode = d[11] if len(d) > 11 else ""
        if mode == "N":
            return None
        speed = _ranged(d[6], 0.0, SPEED_MAX_MPS, "speed", KNOT_MPS)
        course = self._cleared("course", d[7], 0.0, ANGLE_MAX_DEG)
        self.stats.velocities["RMC"] += 1
        return GnssVelocity(stamp_s=stamp_s, speed_mps=speed, course_deg=course, source="RMC")

    def _vtg(self, body: str, fields: list[str], stamp_s: float) -> GnssVelocity | None:
        s = pynmea2.parse(body, check=False)
        d = s.data
        if len(d) < 8:
            raise ValueError("VTG too short")
        mode = d[8] if len(d) > 8 else ""
        if mode == "N":
            return None
        if d[6]:
            speed = _ranged(d[6], 0.0, SPEED_MAX_MPS, "speed", KMH_MPS)
        elif d[4]:
            speed = _ranged(d[4], 0.0, SPEED_MAX_MPS, "speed", KNOT_MPS)
        else:
            return None
        course = self._cleared("course", d[0], 0.0, ANGLE_MAX_DEG)
        self.stats.velocities["VTG"] += 1
        return GnssVelocity(stamp_s=stamp_s, speed_mps=speed, course_deg=course, source="VTG")

    def _heading(
        self, source: str, text: str, ok: bool, stamp_s: float, pitch_text: str = ""
    ) -> GnssHeading:
        h = _ranged(text, 0.0, ANGLE_MAX_DEG, "heading") if ok else math.nan
        pitch = self._cleared("pitch", pitch_text, -PITCH_ABS_MAX_DEG, PITCH_ABS_MAX_DEG)
        valid = math.isfinite(h)
        if valid:
            self.stats.headings[source] += 1
        else:
            self.stats.headings_invalid[source] += 1
        return GnssHeading(
            stamp_s=stamp_s,
            heading_deg=h % 360.0 if valid else math.nan,
            source=source,
            pitch_deg=pitch,
            valid=valid,
        )

    def _hdt(self, body: str, fields: list[str], stamp_s: float) -> GnssHeading:
        s = pynmea2.parse(body, check=False)
        d = s.data
        if not d:
            raise ValueError("HDT too short")
        return self._heading("HDT", d[0], True, stamp_s)

    def _ths(self, body: str, fields: list[str], stamp_s: float) -> GnssHeading:
        # pynmea2 1.19 does not know THS: $--THS,heading,mode
        if len(fields) < 3:
            raise ValueError("THS too short")
        return self._heading("THS", fields[1], fields[2] == "A", stamp_s)

    def _ksxt(self, body: str, fields: list[str], stamp_s: float) -> GnssHeading:
        # $KSXT,utc,lon,lat,height,heading,pitch,track,vel_kmh,roll,pos_q,hdg_q,...
        if len(fields) < 12:
            raise ValueError("KSXT too short")
        hdg_q = fields[11]
        ok = hdg_q != "" and int(hdg_q) == 3
        return self._heading("KSXT", fields[5], ok, stamp_s, fields[6])

    _HANDLERS = {
        "GGA": _gga,
        "GST": _gst_,
        "RMC": _rmc,
        "VTG": _vtg,
        "HDT": _hdt,
        "THS": _ths,
        "KSXT": _ksxt,
    }


# ---------------------------------------------------------------- renderers (simulator side)


def _dm(value_deg: float, deg_digits: int, decimals: int) -> str:
    a = abs(value_deg)
    deg = int(a)
    minutes = (a - deg) * 60.0
    minutes = round(minutes, decimals)
    if minutes >= 60.0:
        deg += 1
        minutes -= 60.0
    return f"{deg:0{deg_digits}d}{minutes:0{3 + decimals}.{decimals}f}"


def _hhmmss(tod_s: float) -> str:
    tod_s = tod_s % 86400.0
    cs = int(round(tod_s * 100.0)) % 8640000
    h, rem = divmod(cs, 360000)
    m, rem = divmod(rem, 6000)
    return f"{h:02d}{m:02d}{rem // 100:02d}.{rem % 100:02d}"


def _opt(v: float | None, fmt: str) -> str:
    return "" if v is None or not math.isfinite(v) else format(v, fmt)


def render_gga(
    tod_s: float,
    lat_deg: float,
    lon_deg: float,
    quality: int,
    num_sats: int = 12,
    hdop: float = 0.8,
    alt_msl_m: float = 0.0,
    geoid_sep_m: float = 0.0,
    age_s: float | None = None,
    station_id: str = "",
    talker: str = "GN",
    decimals: int = 8,
) -> bytes:
    """GGA; quality 0 renders empty position fields."""
    if quality == 0:
        pos = ",,,"
    else:
        pos = (
            f"{_dm(lat_deg, 2, decimals)},{'N' if lat_deg >= 0 else 'S'},"
            f"{_dm(lon_deg, 3, decimals)},{'E' if lon_deg >= 0 else 'W'}"
        )
    body = (
        f"{talker}GGA,{_hhmmss(tod_s)},{pos},{quality},{num_sats:02d},{hdop:.1f},"
        f"{alt_msl_m:.3f},M,{geoid_sep_m:.3f},M,{_opt(age_s, '.1f')},{station_id}"
    )
    return frame(body)


def render_rmc(
    tod_s: float,
    ddmmyy: str,
    lat_deg: float,
    lon_deg: float,
    speed_mps: float,
    course_deg: float | None,
    valid: bool = True,
    mode: str = "R",
    talker: str = "GN",
    decimals: int = 8,
) -> bytes:
    if valid:
        pos = (
            f"{_dm(lat_deg, 2, decimals)},{'N' if lat_deg >= 0 else 'S'},"
            f"{_dm(lon_deg, 3, decimals)},{'E' if lon_deg >= 0 else 'W'}"
        )
        spd = f"{speed_mps / KNOT_MPS:.3f}"
    else:
        pos, spd, mode = ",,,", "", "N"
    body = (
        f"{talker}RMC,{_hhmmss(tod_s)},{'A' if valid else 'V'},{pos},{spd},"
        f"{_opt(course_deg, '.2f')},{ddmmyy},,,{mode},{'S' if valid else 'V'}"
    )
    return frame(body)


def render_gst(
    tod_s: float,
    sigma_lat_m: float | None,
    sigma_lon_m: float | None,
    sigma_alt_m: float | None,
    rms: float | None = None,
    talker: str = "GN",
) -> bytes:
    """GST: rms, ellipse (semi-major, semi-minor, orientation), lat/lon/alt sigma."""
    if sigma_lat_m is None or sigma_lon_m is None:
        major = minor = None
    else:
        major, minor = max(sigma_lat_m, sigma_lon_m), min(sigma_lat_m, sigma_lon_m)
    orient = None if major is None else (0.0 if major == sigma_lat_m else 90.0)
    body = (
        f"{talker}GST,{_hhmmss(tod_s)},{_opt(rms, '.3f')},{_opt(major, '.3f')},"
        f"{_opt(minor, '.3f')},{_opt(orient, '.1f')},{_opt(sigma_lat_m, '.3f')},"
        f"{_opt(sigma_lon_m, '.3f')},{_opt(sigma_alt_m, '.3f')}"
    )
    return frame(body)


def render_hdt(heading_deg: float | None, talker: str = "GN") -> bytes:
    """HDT; None or NaN renders the empty (invalid) heading."""
    return frame(
        f"{talker}HDT,{_opt(None if heading_deg is None else heading_deg % 360.0, '.2f')},T"
    )


def render_ths(heading_deg: float | None, talker: str = "GN") -> bytes:
    """THS; None or NaN renders mode V (invalid) with an empty heading."""
    ok = heading_deg is not None and math.isfinite(heading_deg)
    h = f"{heading_deg % 360.0:.2f}" if ok else ""
    return frame(f"{talker}THS,{h},{'A' if ok else 'V'}")


def render_ksxt(
    utc_yyyymmddhhmmss: str,
    lat_deg: float,
    lon_deg: float,
    height_m: float,
    heading_deg: float | None,
    pitch_deg: float = 0.0,
    track_deg: float = 0.0,
    speed_mps: float = 0.0,
    roll_deg: float = 0.0,
    pos_quality: int = 3,
    heading_quality: int = 3,
    heading_sats: int = 20,
    pos_sats: int = 24,
) -> bytes:
    """Unicore KSXT (XOR checksum variant); speed in km/h on the wire."""
    hd = (
        ""
        if heading_deg is None or not math.isfinite(heading_deg)
        else f"{heading_deg % 360.0:.2f}"
    )
    body = (
        f"KSXT,{utc_yyyymmddhhmmss},{lon_deg:.8f},{lat_deg:.8f},{height_m:.4f},{hd},"
        f"{pitch_deg:.2f},{track_deg % 360.0:.2f},{speed_mps * 3.6:.3f},{roll_deg:.2f},"
        f"{pos_quality},{heading_quality},{heading_sats},{pos_sats},,,,,,,,"
    )
    return frame(body)
