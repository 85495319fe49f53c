"""The recorder: a frame sink that never blocks the loop, and the MCAP writer behind it.

``Recorder.sink(frame)`` (attached with ``Controller.add_frame_sink``) only puts the frame in
a bounded queue: frames are immutable products sharing their arrays, so this copies nothing.
A writer thread turns each frame into MCAP messages: the raw inputs (the taps of
app.attach_taps: every LiDAR datagram, the serial bytes read and the RTCM bytes written, every
CAN frame both ways, the corrections the NTRIP client handed over), the operators' commands and
the tick (clock, decision, wheel targets) in our schemas, and the derived topics in Foxglove's
(derived.py). Chunked and zstd-compressed; the chunk in progress is also closed every
``flush_period_s`` of loop time, so a power cut loses at most that much (the chunks before it
read back: reading.py).

When the disk cannot keep up, the derived topics go first: past half the queue the writer
skips them (``derived_dropped``). A frame the full queue cannot take is dropped whole and
counted (``frames_dropped``); from its tick on the file is not replayable, and a message on
``mower/recorder`` says so at once (a later crash cannot hide it). Log lines (``log_handler``)
are derived too: dropped, never waited for.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import queue
import threading
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

from mcap.writer import CompressionType, Writer
from mcap_protobuf.schema import register_schema

from mower_ctl.frame import Frame
from mower_ctl.geo import RowFrame
from mower_ctl.recording import derived
from mower_ctl.recording.ring import SegmentRing
from mower_ctl.recording.schemas import (
    CAN_STREAMS,
    COMMANDS_TOPIC,
    FIX_TOPIC,
    JSON_SCHEMAS,
    LOG_TOPIC,
    POINTS_TOPIC,
    POSE_TOPIC,
    RAW_TOPICS,
    RECORDER_TOPIC,
    SCENE_TOPIC,
    TF_TOPIC,
    TICK_TOPIC,
    CanFrame,
    RawBytes,
    json_schema_bytes,
)

log = logging.getLogger(__name__)
METADATA_NAME = "mower-ctl"
_STOP = object()


@dataclass(frozen=True)
class RecorderOptions:
    queue_frames: int = 250  # 5 s of ticks
    chunk_bytes: int = 256 * 1024  # uncompressed, before a chunk is closed
    flush_period_s: float = 0.5  # loop time between forced chunk ends (crash loss bound)
    cloud_decimate: int = 4  # every n-th point of a scan in /lidar/points
    scene_period_s: float = 0.2  # /scene at most this often


@dataclass
class RecorderStats:
    frames: int = 0
    frames_dropped: int = 0
    derived_dropped: int = 0
    logs_dropped: int = 0
    messages: int = 0
    bytes_raw: int = 0  # payload bytes handed to the writer (before compression)
    replayable_until_s: float | None = None  # the tick of the first dropped frame
    by_topic: dict[str, int] = field(default_factory=dict)


def config_hash(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()


def tick_record(f: Frame) -> dict[str, Any]:
    """The tick's clock, decision and wheel targets: what a replay compares."""
    g, s, tr, seen = f.guarded, f.sent, f.tracking, f.seen
    d = g.decision if g is not None else None
    pose = f.localized.pose if f.localized is not None else None
    return {
        "t_s": f.t_s,
        "link_lost": bool(g.inputs.operator_link_lost) if g is not None else False,
        "state": d.state.value if d is not None else "",
        "reasons": [r.value for r in d.reasons] if d is not None else [],
        "degraded": [r.value for r in d.degraded] if d is not None else [],
        "speed_scale": d.speed_scale if d is not None else 0.0,
        "blade_on": bool(d.blade_on) if d is not None else False,
        "wanted_mps": list(tr.wanted_mps) if tr is not None else [],
        "gated_mps": [g.gated.left_mps, g.gated.right_mps] if g is not None else [],
        "action": s.action.value if s is not None else "",
        "sent_mps": [s.left_mps, s.right_mps] if s is not None else [],
        "blade_rpm": s.blade_rpm if s is not None else 0.0,
        "zone_points": list(seen.zone_points) if seen and seen.zone_points else None,
        "obstacles": int(len(seen.obstacles_sd)) if seen is not None else 0,
        "persons": int(seen.persons.sum()) if seen is not None else 0,
        "pose": [pose.x_m, pose.y_m, pose.yaw_rad, pose.speed_mps] if pose else [],
    }


def _finite(obj: Any) -> Any:
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    return obj


def _json(obj: Any) -> bytes:
    """JSON of a record; NaN and infinities (not JSON) as null: a wanted speed before the
    gate may be one, and the file must still say so rather than stop recording."""
    try:
        return json.dumps(obj, allow_nan=False, default=str).encode()
    except ValueError:
        return json.dumps(_finite(obj), allow_nan=False, default=str).encode()


class Recorder:
    """One MCAP file of a run, or with ``ring`` (the vehicle) a file per segment of
    ``ring.cfg.segment_s``, each complete in itself (its metadata, schemas, channels).
    ``metadata`` goes into each file's metadata record; ``clock_base_ns`` + loop seconds make
    the log times (Unix nanoseconds)."""

    def __init__(
        self,
        path: str | Path,
        metadata: dict[str, str],
        *,
        rows: RowFrame,
        row_width_m: float,
        row_length_m: float,
        lidar_mount: tuple[float, float, float, float],
        clock_base_ns: int,
        clock: Callable[[], float],
        options: RecorderOptions | None = None,
        stream: BinaryIO | None = None,
        ring: SegmentRing | None = None,
    ) -> None:
        self.path = Path(path)
        self.opt = options or RecorderOptions()
        self.stats = RecorderStats()
        self._queue: queue.Queue = queue.Queue(self.opt.queue_frames)
        self._half = max(1, self.opt.queue_frames // 2)
        self._rows, self._row_width_m, self._row_length_m = rows, row_width_m, row_length_m
        self._mount = lidar_mount
        self._base_ns = clock_base_ns
        self._clock = clock  # the loop's: a log line's time
        self._metadata = metadata
        self.ring = ring
        self._seg_start_s = clock()
        if ring is not None:
            self.path = ring.next_path(self._seg_start_s)
        self._open(stream)
        self._last_flush_s = -math.inf
        self._last_scene_s = -math.inf
        self._announced_drop = False
        self.error: BaseException | None = None
        self.switch_interval_before_s = 0.005  # the GIL's, before a session lowered it
        self._thread = threading.Thread(target=self._run, name="recorder", daemon=True)
        self._thread.start()
        self.log_handler = _QueueLogHandler(self)

    def _open(self, stream: BinaryIO | None = None) -> None:
        self._out = stream if stream is not None else open(self.path, "wb")  # noqa: SIM115
        self._w = Writer(
            self._out, chunk_size=self.opt.chunk_bytes, compression=CompressionType.ZSTD
        )
        self._w.start(profile="", library="mower-ctl recorder")
        self._channels: dict[str, int] = {}
        meta = dict(self._metadata)
        if self.ring is not None:
            meta["segment"] = str(self.ring.current.index)
        self._w.add_metadata(METADATA_NAME, meta)

    def _rotate(self, t_s: float) -> None:
        """The segment is finished (a file of its own), the ring rotated, the next begun."""
        self._state(t_s)
        self._w.finish()
        self._out.close()
        self.ring.closed(t_s)
        self._seg_start_s = t_s
        self.path = self.ring.next_path(t_s)
        self._last_flush_s = -math.inf
        self._last_scene_s = -math.inf
        self._open()

    # ------------------------------------------------------------ the loop's side

    _last_frame: Frame | None = None

    def sink(self, frame: Frame) -> None:
        """The frame sink: queue the frame, never wait. A tick in which no task was due (the
        vehicle's clock gave the same time twice) hands over the same frame again: skipped."""
        if frame is self._last_frame:
            return
        self._last_frame = frame
        try:
            self._queue.put_nowait(("frame", frame))
        except queue.Full:
            self.stats.frames_dropped += 1
            if self.stats.replayable_until_s is None:
                self.stats.replayable_until_s = frame.t_s
                log.warning(
                    "recorder: the disk does not keep up, frames dropped from t = %.2f s "
                    "(the file is not replayable from there)",
                    frame.t_s,
                )

    def note(self, t_s: float, command: str, detail: str = "") -> None:
        """An input to the supervisor from outside the inbox (the vehicle's autostart, a
        stop asked by a signal), recorded with the commands (``supervisor.start``,
        ``supervisor.request_stop``): a replay gives it before the next tick, as it came."""
        try:
            self._queue.put_nowait(
                ("note", {"t_s": t_s, "command": command, "id": "", "source": detail})
            )
        except queue.Full:
            self.stats.frames_dropped += 1  # an input lost: not replayable from here
            if self.stats.replayable_until_s is None:
                self.stats.replayable_until_s = t_s

    def offer_log(self, record: logging.LogRecord) -> None:
        try:
            self._queue.put_nowait(("log", (self._ns(self._clock()), record)))
        except queue.Full:
            self.stats.logs_dropped += 1

    def close(self, leftover_raw: Iterable[tuple[str, tuple]] = ()) -> RecorderStats:
        """Write what is queued (and the raw traffic after the last tick), the final state
        and the summary; close the file."""
        self._queue.put(("raw", tuple(leftover_raw)))
        self._queue.put((_STOP, None))
        self._thread.join()
        if self.error is None:
            self._state(self._last_t_s)
            self._w.finish()
        self._out.close()
        if self.ring is not None:
            self.ring.closed(self._last_t_s)
        return self.stats

    # ------------------------------------------------------------ the writer thread

    _last_t_s = 0.0

    def _run(self) -> None:
        q = self._queue
        while True:
            kind, item = q.get()
            if kind is _STOP:
                return
            try:
                if kind == "frame":
                    self._frame(item, derived_too=q.qsize() < self._half)
                elif kind == "raw":
                    self._raw(item)
                elif kind == "note":
                    self._put(COMMANDS_TOPIC, item["t_s"], _json(item))
                else:
                    self._log(item)
            except Exception as exc:  # a full disk: counted, logged once, the loop goes on
                if self.error is None:
                    log.exception("recorder: writing %s failed; recording stops", self.path)
                self.error = exc
                while q.get()[0] is not _STOP:  # drain so the sink never sees it full
                    pass
                return

    def _ns(self, t_s: float) -> int:
        return self._base_ns + round(t_s * 1e9)

    def _channel(self, topic: str, make: Callable[[], tuple[int, str]]) -> int:
        cid = self._channels.get(topic)
        if cid is None:
            schema_id, encoding = make()
            cid = self._w.register_channel(topic, encoding, schema_id)
            self._channels[topic] = cid
            self.stats.by_topic[topic] = 0
        return cid

    def _put(self, topic: str, t_s: float | int, data: bytes, cls: Any = None) -> None:
        if cls is None:
            cid = self._channel(
                topic,
                lambda: (
                    self._w.register_schema(
                        JSON_SCHEMAS[topic]["title"], "jsonschema", json_schema_bytes(topic)
                    ),
                    "json",
                ),
            )
        else:
            cid = self._channel(topic, lambda: (register_schema(self._w, cls), "protobuf"))
        ns = t_s if isinstance(t_s, int) else self._ns(t_s)
        self._w.add_message(cid, ns, data, ns)
        st = self.stats
        st.messages += 1
        st.bytes_raw += len(data)
        st.by_topic[topic] += 1

    def _proto(self, topic: str, ns: int, msg: Any) -> None:
        self._put(topic, ns, msg.SerializeToString(), type(msg))

    def _raw(self, raw: Iterable[tuple[str, tuple]]) -> None:
        for stream, items in raw:
            topic = RAW_TOPICS[stream]
            if stream in CAN_STREAMS:
                for t, m in items:
                    msg = CanFrame(
                        t_s=t,
                        id=m.arbitration_id,
                        data=bytes(m.data),
                        extended=m.is_extended_id,
                        remote=m.is_remote_frame,
                        error=m.is_error_frame,
                    )
                    self._put(topic, t, msg.SerializeToString(), CanFrame)
            elif stream == "lidar":
                for t, data, host, port in items:
                    msg = RawBytes(t_s=t, data=data, host=host, port=port)
                    self._put(topic, t, msg.SerializeToString(), RawBytes)
            else:
                for t, data in items:
                    self._put(topic, t, RawBytes(t_s=t, data=data).SerializeToString(), RawBytes)

    def _frame(self, f: Frame, derived_too: bool) -> None:
        st = self.stats
        if self.ring is not None and f.t_s - self._seg_start_s >= self.ring.cfg.segment_s:
            self._rotate(f.t_s)
        st.frames += 1
        self._last_t_s = f.t_s
        self._raw(f.drained.raw)
        for c in f.commands:
            if c.command.value == "mark" and self.ring is not None:
                self.ring.event()  # an operator's mark: its segments are kept
            rec = {"t_s": f.t_s, "command": c.command.value, "id": c.id or "", "source": c.source}
            if math.isfinite(c.received_s):
                rec["received_s"] = c.received_s
            self._put(COMMANDS_TOPIC, f.t_s, _json(rec))
        tick = tick_record(f)
        self._put(TICK_TOPIC, f.t_s, _json(tick))
        if self.ring is not None:
            self._events(tick)
        if st.replayable_until_s is not None and not self._announced_drop:
            self._announced_drop = True
            self._state(f.t_s)
        if derived_too:
            self._derived(f)
        else:
            st.derived_dropped += 1
        if f.t_s - self._last_flush_s >= self.opt.flush_period_s:
            self._last_flush_s = f.t_s
            self._w.flush()

    _prev_state = ""
    _prev_reasons: frozenset = frozenset()

    def _events(self, tick: dict) -> None:
        """A fault latched or an intrusion stop (an operator's mark: _frame): the ring keeps
        this segment and its neighbours."""
        reasons = frozenset(tick["reasons"])
        fault = tick["state"] == "FAULT" and self._prev_state != "FAULT"
        intrusion = "intrusion" in reasons and "intrusion" not in self._prev_reasons
        if fault or intrusion:
            self.ring.event()
        self._prev_state, self._prev_reasons = tick["state"], reasons

    def _state(self, t_s: float) -> None:
        st = self.stats
        self._put(
            RECORDER_TOPIC,
            t_s,
            _json(
                {
                    "t_s": t_s,
                    "frames": st.frames,
                    "frames_dropped": st.frames_dropped,
                    "derived_dropped": st.derived_dropped,
                    "replayable": st.replayable_until_s is None,
                    "replayable_until_s": st.replayable_until_s,
                }
            ),
        )

    def _derived(self, f: Frame) -> None:
        ns = self._ns(f.t_s)
        cloud = derived.point_cloud(f, ns, self.opt.cloud_decimate)
        if cloud is not None:
            self._proto(POINTS_TOPIC, ns, cloud)
        for fix_ns, fix in derived.location_fixes(f, self._ns):
            self._proto(FIX_TOPIC, fix_ns, fix)
        tf, pose = derived.transforms(f, ns, self._mount)
        if tf is not None:
            self._proto(TF_TOPIC, ns, tf)
            self._proto(POSE_TOPIC, ns, pose)
        if f.t_s - self._last_scene_s >= self.opt.scene_period_s:
            self._last_scene_s = f.t_s
            self._proto(
                SCENE_TOPIC,
                ns,
                derived.scene(f, ns, self._rows, self._row_width_m, self._row_length_m),
            )

    def _log(self, item: tuple[int, logging.LogRecord]) -> None:
        ns, record = item
        self._proto(LOG_TOPIC, ns, derived.log_message(record, ns))


class _QueueLogHandler(logging.Handler):
    """Log lines into the recorder's queue (never waits: dropped and counted when full)."""

    def __init__(self, recorder: Recorder) -> None:
        super().__init__(logging.INFO)
        self._rec = recorder

    def emit(self, record: logging.LogRecord) -> None:
        if record.name.startswith("mower_ctl.recording"):
            return  # the recorder's own words about itself would feed back
        self._rec.offer_log(record)
