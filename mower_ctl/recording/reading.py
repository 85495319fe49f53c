"""Reading a recording back, finished or not.

A recording cut short (SIGKILL, a power cut, a full disk) has no summary and ends inside a
record. :func:`scan` reads it as a stream, chunk by chunk, checking each chunk's CRC, up to
the last complete chunk, and says how much it recovered (:class:`Recovered`); a finished file
reads the same way to its footer. ``mower-ctl record info FILE`` prints that.
"""

from __future__ import annotations

import dataclasses
import json
import multiprocessing
import pickle
import signal
import zlib
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from mcap.exceptions import McapError
from mcap.records import Channel, Chunk, DataEnd, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk

from mower_ctl.recording.recorder import METADATA_NAME
from mower_ctl.recording.schemas import RECORDER_TOPIC, TICK_TOPIC


class RecordingError(ValueError):
    """Not a recording this program can read (the message says why)."""


@dataclass
class Recovered:
    """What a read got out of a file."""

    path: str
    size_bytes: int = 0
    read_bytes: int = 0  # up to the end of the last complete record
    chunks: int = 0
    messages: int = 0
    finished: bool = False  # the file ends with its footer
    bad_chunks: int = 0  # a chunk whose CRC or compression failed (skipped)
    stopped_by: str = ""  # why the read ended before a footer
    by_topic: Counter = field(default_factory=Counter)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    first_s: float | None = None  # loop time of the first and last tick
    last_s: float | None = None
    ticks: int = 0
    replayable: bool = True
    replayable_until_s: float | None = None

    def as_dict(self) -> dict:
        return {
            "path": self.path,
            "size_bytes": self.size_bytes,
            "read_bytes": self.read_bytes,
            "recovered_fraction": self.read_bytes / self.size_bytes if self.size_bytes else 0.0,
            "finished": self.finished,
            "stopped_by": self.stopped_by,
            "chunks": self.chunks,
            "bad_chunks": self.bad_chunks,
            "messages": self.messages,
            "ticks": self.ticks,
            "first_s": self.first_s,
            "last_s": self.last_s,
            "replayable": self.replayable,
            "replayable_until_s": self.replayable_until_s,
            "topics": dict(sorted(self.by_topic.items())),
            "metadata": {
                k: {n: v for n, v in m.items() if not n.endswith("_yaml")}
                for k, m in self.metadata.items()
            },
        }


@dataclass(frozen=True, slots=True)
class Item:
    topic: str
    log_time_ns: int
    data: bytes
    schema: Schema | None
    encoding: str


def scan(path: str | Path, out: Recovered | None = None) -> Iterator[Item]:
    """Every message of the file in file order, as far as it can be read; ``out`` fills
    with what was recovered (complete once the iterator is exhausted)."""
    p = Path(path)
    rec = out if out is not None else Recovered(str(p))
    try:
        f = open(p, "rb")  # noqa: SIM115
    except OSError as exc:
        raise RecordingError(f"{p}: {exc.strerror}") from None
    with f:
        rec.size_bytes = p.stat().st_size
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        reader = StreamReader(f, skip_magic=False, emit_chunks=True)
        try:
            for r in reader.records:
                if isinstance(r, Chunk):
                    try:
                        inner = breakup_chunk(r, validate_crc=True)
                    except (McapError, ValueError, zlib.error) as exc:
                        rec.bad_chunks += 1
                        rec.stopped_by = f"chunk {rec.chunks + rec.bad_chunks}: {exc}"
                        continue
                    rec.chunks += 1
                    for x in inner:
                        yield from _record(x, schemas, channels, rec)
                else:
                    yield from _record(r, schemas, channels, rec)
                if isinstance(r, (DataEnd, Footer)):
                    rec.finished = isinstance(r, Footer) or rec.finished
                rec.read_bytes = f.tell()
        except McapError as exc:
            if rec.size_bytes < 8:
                raise RecordingError(f"{p}: not an MCAP file ({str(exc) or 'too short'})") from None
            if not rec.chunks and not rec.messages and not rec.metadata:
                raise RecordingError(f"{p}: not an MCAP recording ({exc or 'empty'})") from None
            rec.stopped_by = rec.stopped_by or (
                "the file ends inside a record (unfinished: cut short while writing)"
            )
        rec.read_bytes = min(rec.read_bytes, rec.size_bytes)
        if rec.finished:
            rec.read_bytes = rec.size_bytes


def _record(r, schemas, channels, rec: Recovered) -> Iterator[Item]:
    if isinstance(r, Schema):
        schemas[r.id] = r
    elif isinstance(r, Channel):
        channels[r.id] = r
    elif isinstance(r, Metadata):
        rec.metadata[r.name] = dict(r.metadata)
    elif isinstance(r, Message):
        ch = channels.get(r.channel_id)
        if ch is None:
            return
        rec.messages += 1
        rec.by_topic[ch.topic] += 1
        if ch.topic == TICK_TOPIC:
            t = json.loads(r.data)["t_s"]
            rec.ticks += 1
            rec.first_s = t if rec.first_s is None else rec.first_s
            rec.last_s = t
        elif ch.topic == RECORDER_TOPIC:
            state = json.loads(r.data)
            if not state.get("replayable", True):
                rec.replayable = False
                rec.replayable_until_s = state.get("replayable_until_s")
        yield Item(ch.topic, r.log_time, r.data, schemas.get(ch.schema_id), ch.message_encoding)


AHEAD_BATCH = 256  # messages a batch, from the reading process to the replaying one
AHEAD_STALL_S = 30.0  # no batch from the reading process for this long: it is stuck


def scan_ahead(
    path: str | Path, out: Recovered, topics: frozenset[str] | None = None
) -> Iterator[tuple[str, bytes]]:
    """:func:`scan`'s (topic, data), ``topics`` only (None: all), read by a child process:
    the file is read, decompressed and split into messages on another core while this one
    uses them. The child blocks on the pipe once a batch is in it unread, so it runs at most
    about two batches ahead. ``out`` holds the metadata from the first batch on, and all of
    :class:`Recovered` once the iterator is exhausted. A :class:`RecordingError` in the child
    is raised here as it is; the child failing otherwise (an error reading the file, a bug,
    killed) raises a RecordingError that says so, with the child's message and exit code.
    Stopping early (closing the iterator) ends the child: the pipe breaks under it."""
    ctx = multiprocessing.get_context("fork")
    mine, theirs = ctx.Pipe(duplex=False)
    child = ctx.Process(
        target=_read_ahead, args=(str(path), out.path, topics, theirs, mine), daemon=True
    )
    child.start()
    theirs.close()
    try:
        while True:
            if not mine.poll(AHEAD_STALL_S):
                raise RecordingError(
                    f"{path}: the reading process sent nothing for {AHEAD_STALL_S:g} s"
                )
            try:
                kind, body = pickle.loads(mine.recv_bytes())
            except (EOFError, OSError):
                child.join(timeout=1.0)
                raise RecordingError(
                    f"{path}: the reading process ended early (exit code {child.exitcode})"
                ) from None
            if kind == "items":
                metadata, items = body
                if metadata is not None:
                    out.metadata.update(metadata)
                yield from items
            elif kind == "done":
                for f in dataclasses.fields(Recovered):
                    setattr(out, f.name, getattr(body, f.name))
                return
            elif kind == "error":
                raise RecordingError(body)
            else:
                raise RecordingError(f"{path}: the reading process failed: {body}")
    finally:
        mine.close()  # the child's next write breaks: it ends
        child.join(timeout=2.0)
        if child.is_alive():
            child.kill()
            child.join()


def _read_ahead(path: str, name: str, topics: frozenset[str] | None, conn, other_end) -> None:
    other_end.close()  # else the pipe never breaks when the reader goes away
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # not the parent's handlers
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's: it ends us
    rec = Recovered(name)
    batch: list[tuple[str, bytes]] = []
    sent_metadata = False

    def send(kind, body) -> None:
        conn.send_bytes(pickle.dumps((kind, body), protocol=pickle.HIGHEST_PROTOCOL))

    try:
        for item in scan(path, rec):
            if topics is None or item.topic in topics:
                batch.append((item.topic, item.data))
            if len(batch) >= AHEAD_BATCH:
                send("items", (None if sent_metadata else dict(rec.metadata), batch))
                sent_metadata, batch = True, []
        send("items", (None if sent_metadata else dict(rec.metadata), batch))
        send("done", rec)
    except RecordingError as exc:
        send("error", str(exc))
    except (BrokenPipeError, ConnectionResetError):
        pass  # the reader stopped early
    except Exception as exc:  # noqa: BLE001 - handed to the reader, which raises it
        try:
            send("failed", f"{type(exc).__name__}: {exc}")
        except OSError:
            pass
    finally:
        conn.close()


def info(path: str | Path) -> Recovered:
    """Read the whole file (finished or not) and say what it holds."""
    rec = Recovered(str(path))
    for _ in scan(path, rec):
        pass
    return rec


def run_metadata(rec: Recovered) -> dict[str, str]:
    meta = rec.metadata.get(METADATA_NAME)
    if meta is None:
        raise RecordingError(f"{rec.path}: no {METADATA_NAME} metadata (not our recording)")
    return meta


def format_info(rec: Recovered) -> str:
    d = rec.as_dict()
    meta = rec.metadata.get(METADATA_NAME, {})
    lines = [
        f"{rec.path}: {'finished' if rec.finished else 'UNFINISHED'}, "
        f"{rec.size_bytes} bytes, {rec.chunks} chunks, {rec.messages} messages",
    ]
    if not rec.finished:
        lines.append(
            f"  recovered {rec.read_bytes} of {rec.size_bytes} bytes "
            f"({100 * d['recovered_fraction']:.1f} %) up to the last complete chunk; "
            f"{rec.stopped_by or 'no footer'}"
        )
    if rec.bad_chunks:
        lines.append(f"  {rec.bad_chunks} damaged chunks skipped")
    if rec.ticks:
        lines.append(f"  {rec.ticks} ticks, loop time {rec.first_s:.2f} .. {rec.last_s:.2f} s")
    lines.append(
        "  replayable"
        if rec.replayable
        else f"  NOT replayable from t = {rec.replayable_until_s} s (the recorder dropped frames)"
    )
    for k in (
        "version",
        "commit",
        "mode",
        "robot_id",
        "start_time",
        "config_sha256",
        "site_sha256",
    ):
        if k in meta:
            lines.append(f"  {k}: {meta[k]}")
    for topic, n in sorted(rec.by_topic.items()):
        lines.append(f"  {topic}: {n}")
    return "\n".join(lines)
