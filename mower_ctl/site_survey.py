"""``mower-ctl site record-row-end``: a point of the site from the receiver's averaged RTK fix.

Commissioning (docs/deploy.md, step 5): stand the antenna over a row end (or the point chosen
as the datum), then this opens the GNSS device of the configuration, waits for RTK fixed,
averages the RTK fixed positions over N seconds and prints the point in WGS84 and, once the
file's site is set, in the site's row frame (s along the row, d to its left). Fixes of any
other quality during the average are skipped and counted. The point is the antenna's, not
the vehicle's reference point: the lever arm needs a heading, which a vehicle at rest may not
have.

It reads only what it needs of the file: the ``gnss`` port keys, and the ``site`` when none
of its values is still a placeholder (so the datum itself can be recorded first).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

from drivers.gnss import GnssDriver
from drivers.serial_config import GnssPortConfig
from mower_base.messages import GnssFix
from mower_base.params import build, load_yaml
from mower_base.scenario import World
from mower_ctl.config.vehicle import placeholder_keys
from mower_ctl.geo import LocalFrame, RowFrame

RTK_FIXED = 4
POLL_PERIOD_S = 0.05


@dataclass(frozen=True, slots=True)
class SurveyInputs:
    port: GnssPortConfig
    site: World | None  # None: the file's site is not set yet (missing or a placeholder left)
    why_no_site: str = ""


@dataclass(frozen=True, slots=True)
class SurveyedPoint:
    lat_deg: float
    lon_deg: float
    alt_m: float
    fixes: int  # RTK fixed positions averaged
    skipped: int  # positions of another quality during the average
    spread_m: float  # RMS horizontal distance of the fixes from their mean
    seconds: float


class SurveyError(RuntimeError):
    """No RTK fixed in time, or none to average: the message says what was seen."""


def survey_inputs(path: str | Path) -> SurveyInputs:
    """The GNSS port and the site of a configuration file (ConfigError names a bad key)."""
    data = load_yaml(path) or {}
    source = str(path)
    if not isinstance(data, Mapping):
        data = {}
    names = {f.name for f in dataclasses.fields(GnssPortConfig)}
    gnss = data.get("gnss") if isinstance(data.get("gnss"), Mapping) else {}
    port = build(GnssPortConfig, {k: v for k, v in gnss.items() if k in names}, source, "gnss")
    site_raw = data.get("site")
    if site_raw is None:
        return SurveyInputs(port, None, "the file gives no site")
    left = placeholder_keys(site_raw, "site")
    if left:
        return SurveyInputs(port, None, f"the site still has placeholders: {', '.join(left)}")
    return SurveyInputs(port, build(World, site_raw, source, "site"))


def average(fixes: list[GnssFix], skipped: int, seconds: float) -> SurveyedPoint:
    """The mean position of ``fixes`` (horizontal in a tangent frame at the first fix)."""
    if not fixes:
        raise SurveyError(f"no RTK fixed position to average in {seconds:g} s")
    ref = LocalFrame(fixes[0].lat_deg, fixes[0].lon_deg, fixes[0].alt_m)
    enu = [ref.to_enu(f.lat_deg, f.lon_deg, f.alt_m) for f in fixes]
    n = len(enu)
    mean = tuple(sum(p[i] for p in enu) / n for i in range(3))
    spread = math.sqrt(sum((p[0] - mean[0]) ** 2 + (p[1] - mean[1]) ** 2 for p in enu) / n)
    lat, lon, alt = ref.to_geodetic(*mean)
    return SurveyedPoint(lat, lon, alt, n, skipped, spread, seconds)


def record_point(
    port: GnssPortConfig,
    seconds: float,
    wait_s: float,
    clock: Callable[[], float] = time.monotonic,
    sleep: Callable[[float], None] = time.sleep,
    say: Callable[[str], None] = print,
) -> SurveyedPoint:
    """Open the receiver, wait up to ``wait_s`` for RTK fixed, average ``seconds`` of it.
    DeviceNotFoundError: the device is missing; SurveyError: no RTK fixed."""
    gnss = GnssDriver(port)
    t0 = clock()
    gnss.start(t0)
    try:
        qualities: dict[int, int] = {}
        while True:  # wait for RTK fixed
            now = clock()
            fixed = [m for m in gnss.poll(now) if isinstance(m, GnssFix)]
            for f in fixed:
                qualities[f.quality] = qualities.get(f.quality, 0) + 1
            if any(f.quality == RTK_FIXED for f in fixed):
                break
            if now - t0 >= wait_s:
                seen = ", ".join(f"quality {q}: {n}" for q, n in sorted(qualities.items()))
                raise SurveyError(
                    f"no RTK fixed within {wait_s:g} s ({seen or 'no position at all'}); "
                    "check the corrections and the sky view"
                )
            sleep(POLL_PERIOD_S)
        say(f"RTK fixed after {now - t0:.1f} s: averaging {seconds:g} s, keep the antenna still")
        start, fixes, skipped = now, [], 0
        while (now := clock()) - start < seconds:
            for f in (m for m in gnss.poll(now) if isinstance(m, GnssFix)):
                if f.quality == RTK_FIXED:
                    fixes.append(f)
                else:
                    skipped += 1
            sleep(POLL_PERIOD_S)
        return average(fixes, skipped, seconds)
    finally:
        gnss.close()


def report(point: SurveyedPoint, inputs: SurveyInputs) -> dict:
    """What the command prints (as JSON with --json): WGS84, and the row frame if set."""
    out: dict = {
        "wgs84": {
            "lat_deg": round(point.lat_deg, 9),
            "lon_deg": round(point.lon_deg, 9),
            "alt_m": round(point.alt_m, 4),
        },
        "fixes": point.fixes,
        "skipped": point.skipped,
        "spread_m": round(point.spread_m, 4),
        "seconds": point.seconds,
        "row": None,
    }
    if inputs.site is not None:
        enu = LocalFrame.from_world(inputs.site).to_enu(point.lat_deg, point.lon_deg, point.alt_m)
        s, d = RowFrame.from_world(inputs.site).to_row(enu[0], enu[1])
        out["row"] = {"s_m": round(s, 4), "d_m": round(d, 4)}
    return out


def format_report(r: dict, why_no_site: str) -> str:
    w = r["wgs84"]
    lines = [
        f"WGS84 (the antenna): lat {w['lat_deg']:.9f} lon {w['lon_deg']:.9f} "
        f"alt {w['alt_m']:.3f} m (ellipsoidal)",
        f"  mean of {r['fixes']} RTK fixed positions over {r['seconds']:g} s, spread "
        f"{100 * r['spread_m']:.1f} cm RMS; {r['skipped']} of other quality skipped",
        f"  as the datum:       datum: {{lat_deg: {w['lat_deg']:.9f}, lon_deg: "
        f"{w['lon_deg']:.9f}, alt_m: {w['alt_m']:.3f}}}",
        f"  as a pass end:      end_wgs84: [{w['lat_deg']:.9f}, {w['lon_deg']:.9f}]",
    ]
    if r["row"] is not None:
        s, d = r["row"]["s_m"], r["row"]["d_m"]
        lines.append(f"row frame of the site: s {s:.3f} m, d {d:+.3f} m   end: [{s:.3f}, {d:.3f}]")
    else:
        lines.append(f"row frame: - ({why_no_site})")
    return "\n".join(lines)
