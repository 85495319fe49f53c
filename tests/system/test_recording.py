"""The black box (issue 19): a lockstep run recorded as MCAP, read back, decoded with each
channel's declared schema, replayed through the loop tick for tick, and exported."""

from __future__ import annotations

import json
import logging
import subprocess
import sys
from collections import Counter

import jsonschema
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from mower_base.scenario import paper_scenario_path
from mower_ctl.config import load_config, load_scenario
from mower_ctl.recording import reading
from mower_ctl.recording.replay import replay
from mower_ctl.recording.schemas import RAW_TOPICS, CanFrame, RawBytes
from mower_ctl.sim import DEFAULT_CONFIG, SimRun
from sim_hw.orchard import Fault

# the tests share the module's run: one worker takes them all (--dist loadgroup)
pytestmark = [pytest.mark.timeout(600), pytest.mark.xdist_group(__name__)]
CFG = load_config(DEFAULT_CONFIG)
FOXGLOVE = {
    "lidar/points": "foxglove.PointCloud",
    "gnss/fix": "foxglove.LocationFix",
    "tf": "foxglove.FrameTransforms",
    "pose": "foxglove.PoseInFrame",
    "scene": "foxglove.SceneUpdate",
    "log": "foxglove.Log",
}


def record(path, faults=(), **kw):
    sc = load_scenario(paper_scenario_path("paper_field_1"))
    r = SimRun(sc, CFG, faults=tuple(Fault.parse(f) for f in faults), record=path, **kw)
    summary = r.run()
    return r, summary


@pytest.fixture(scope="module")
def field1(tmp_path_factory):
    path = tmp_path_factory.mktemp("rec") / "field1.mcap"
    root = logging.getLogger()
    level = root.level
    root.setLevel(logging.INFO)  # as the command line has it: the log lines are recorded
    try:
        r, summary = record(path)
    finally:
        root.setLevel(level)
    assert summary["success"]
    return path, r


def raw_sizes(path):
    count, size = Counter(), Counter()
    for item in reading.scan(path):
        if item.topic.startswith("raw/can"):
            count[item.topic] += 1
        elif item.topic.startswith("raw/"):
            count[item.topic] += 1
            size[item.topic] += len(RawBytes.FromString(item.data).data)
    return count, size


def test_reading_ahead_in_a_child_gives_what_scan_gives(field1, tmp_path):
    """replay reads the file in a child process (reading.scan_ahead): the same messages in
    the same order as scan, the same Recovered; a cut file and a file that is no recording
    alike; a consumer that stops early leaves no child behind."""
    import multiprocessing

    path, _ = field1
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    for p in (path, cut):
        ref = reading.Recovered(str(p))
        want = [(i.topic, i.data) for i in reading.scan(p, ref)]
        got_rec = reading.Recovered(str(p))
        topics = frozenset(RAW_TOPICS.values())
        got = list(reading.scan_ahead(p, got_rec))
        assert got == want and got_rec == ref
        assert len(got) > 10_000
        assert list(reading.scan_ahead(p, reading.Recovered(str(p)), topics)) == [
            w for w in want if w[0] in topics
        ]
    assert not ref.finished and ref.chunks > 0  # the cut one
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    with pytest.raises(reading.RecordingError, match="junk.mcap: not an MCAP recording"):
        list(reading.scan_ahead(junk, reading.Recovered(str(junk))))
    it = reading.scan_ahead(path, reading.Recovered(str(path)))
    next(it)
    (child,) = multiprocessing.active_children()
    it.close()  # stopped after one message: the pipe breaks under the child, it ends itself
    assert child.exitcode == 0 and multiprocessing.active_children() == []


def test_reading_ahead_says_when_the_reading_process_fails(monkeypatch):
    """An error in the child that is not a RecordingError (a disk's EIO, a bug) reaches the
    reader as a RecordingError naming it, not a hang and not a silent end."""

    def failing(path, rec):
        rec.metadata["m"] = {}
        for i in range(1000):
            if i == 300:
                raise OSError(5, "Input/output error")
            yield reading.Item("t", i, b"x" * 1200, None, "")

    monkeypatch.setattr(reading, "scan", failing)  # the forked child inherits it
    got = []
    with pytest.raises(reading.RecordingError, match=r"failed: OSError: \[Errno 5\] Input/out"):
        got.extend(reading.scan_ahead("f.mcap", reading.Recovered("f.mcap")))
    assert len(got) == 256  # the first batch came through


def test_reading_ahead_says_when_the_reading_process_is_killed(monkeypatch):
    """The child killed mid-file (OOM, a kill -9): the reader is told, with the exit code,
    after what came through; it neither hangs nor ends as if the file had ended."""
    import os
    import signal

    def killed(path, rec):
        rec.metadata["m"] = {}
        for i in range(1000):
            if i == 300:
                os.kill(os.getpid(), signal.SIGKILL)
            yield reading.Item("t", i, b"x" * 1200, None, "")

    monkeypatch.setattr(reading, "scan", killed)
    got = []
    with pytest.raises(reading.RecordingError, match=r"ended early \(exit code -9\)"):
        got.extend(reading.scan_ahead("f.mcap", reading.Recovered("f.mcap")))
    assert len(got) == 256


def test_taps_hold_what_the_drivers_counted(field1):
    path, r = field1
    count, size = raw_sizes(path)
    dev = r.devices
    assert count[RAW_TOPICS["lidar"]] == dev.lidar.counters["datagrams"] > 700 * 30
    assert size[RAW_TOPICS["gnss_rx"]] == dev.gnss.reader.counters["bytes"] > 0
    assert size[RAW_TOPICS["gnss_tx"]] == dev.gnss.reader.tx_counters["tx_bytes"] > 0
    assert size[RAW_TOPICS["imu_rx"]] == dev.imu.reader.counters["bytes"] > 0
    assert count[RAW_TOPICS["can_tx"]] == dev.drives.counters["tx_frames"] > 0
    assert count[RAW_TOPICS["can_rx"]] == dev.drives.counters["frames_rx"] > 0
    assert r.record_stats.frames_dropped == 0 and r.record_stats.frames == r.ctl.loop.ticks


def test_every_channel_decodes_with_its_declared_schema(field1):
    path, _ = field1
    with open(path, "rb") as f:
        rd = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = rd.get_summary()
        names = {ch.topic: summary.schemas[ch.schema_id].name for ch in summary.channels.values()}
        for topic, name in FOXGLOVE.items():
            assert names[topic] == name
        for ch in summary.channels.values():
            schema = summary.schemas[ch.schema_id]
            assert (ch.message_encoding, schema.encoding) in (
                ("protobuf", "protobuf"),
                ("json", "jsonschema"),
            ), ch.topic
        seen = Counter()
        validators = {}
        for schema, channel, message in rd.iter_messages():
            if channel.message_encoding == "json":
                v = validators.setdefault(
                    channel.topic, jsonschema.Draft202012Validator(json.loads(schema.data))
                )
                v.validate(json.loads(message.data))
            seen[channel.topic] += 1
        f.seek(0)
        decoded = Counter()
        for _s, channel, _m, proto in make_reader(
            f, decoder_factories=[DecoderFactory()]
        ).iter_decoded_messages(
            topics=[c.topic for c in summary.channels.values() if c.message_encoding == "protobuf"]
        ):
            assert type(proto).DESCRIPTOR.full_name == names[channel.topic]
            decoded[channel.topic] += 1
    assert sum(seen.values()) == summary.statistics.message_count
    assert all(decoded[t] == seen[t] for t in decoded) and len(decoded) >= 12
    assert seen["mower/tick"] > 2000 and seen["lidar/points"] > 300


def test_metadata_names_the_run(field1):
    path, r = field1
    rec = reading.info(path)
    meta = reading.run_metadata(rec)
    assert rec.finished and rec.replayable and rec.ticks == r.ctl.loop.ticks
    assert len(meta["commit"]) >= 7 and meta["version"] and meta["robot_id"] == "mower1"
    assert len(meta["config_sha256"]) == 64 and "config_yaml" in meta and "site_yaml" in meta
    assert meta["start_time"].startswith("20")


def test_replay_matches_every_tick(field1):
    path, r = field1
    rep = replay(path)
    assert rep.ticks == r.ctl.loop.ticks and rep.ticks_matched == rep.ticks
    assert rep.first_difference is None


def test_replay_cli_json_and_window(field1):
    path, _ = field1
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "mower_ctl.cli",
            "replay",
            str(path),
            "--from",
            "10",
            "--until",
            "20",
            "--json",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr
    rep = json.loads(out.stdout)
    assert rep["ticks"] == rep["ticks_matched"] and 490 <= rep["ticks"] <= 510
    assert rep["first_difference"] is None


def test_a_changed_safety_zone_changes_the_stops(tmp_path):
    """A person steps in 2 m ahead at 8 s: recorded, the intrusion zone (to 3 m ahead)
    pauses the robot. Replayed with that zone ending 1 m ahead, the intrusion pause is gone;
    the person check pauses it later, and the report shows both. Recorded until 20 s: the
    person left at 14 s and the robot went on (the row's end adds nothing to the replay)."""
    path = tmp_path / "person.mcap"
    r, summary = record(path, faults=("person@8+6",), duration_s=20.0)
    assert summary["collisions"] == []
    *_, (_t, state, _blade, speed_mps, _rpm) = r.trace
    assert state == "RUNNING" and speed_mps > 0.2  # going on after the pause
    same = replay(path)
    assert same.matched, same.first_difference
    rep = replay(path, sets={"safety.intrusion_zone.x_max_m": 1.0})
    assert not rep.matched and rep.ticks == same.ticks
    assert rep.recorded.holds == same.recorded.holds == same.replayed.holds
    recorded = [h for h in rep.recorded.holds if h["state"] == "PAUSED"]
    replayed = [h for h in rep.replayed.holds if h["state"] == "PAUSED"]
    assert recorded and recorded[0]["reasons"] == ["intrusion"] and 8.0 <= recorded[0]["t_s"]
    assert not any("intrusion" in h["reasons"] for h in replayed)
    assert replayed and replayed[0]["t_s"] > recorded[0]["t_s"]
    d = rep.first_difference
    assert round(d["t_s"], 3) == recorded[0]["t_s"] and d["recorded"]["state"] == "PAUSED"
    assert d["replayed"]["state"] == "RUNNING" and rep.max_wheel_diff_mps > 0.1


def test_replay_with_a_gnss_loss_matches(tmp_path):
    path = tmp_path / "gnss.mcap"
    _r, summary = record(path, faults=("gnss-loss@6+4",), duration_s=14.0)  # the fix is back
    rep = replay(path)
    assert rep.matched, rep.first_difference
    assert any(h["state"] == "PAUSED" for h in rep.recorded.holds)


def test_exports_read_back_with_other_tools(field1, tmp_path):
    import shutil

    import dpkt
    import pynmea2

    from drivers.pcap import read_udp

    path, r = field1
    out = {k: tmp_path / f"run.{k}" for k in ("pcap", "candump", "nmea")}
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "mower_ctl.cli",
            "record",
            "export",
            str(path),
            *(x for k, p in out.items() for x in (f"--{k}", str(p))),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 0, res.stderr
    recorded = [
        RawBytes.FromString(i.data) for i in reading.scan(path) if i.topic == RAW_TOPICS["lidar"]
    ]
    # pcap: dpkt and the project's reader see the same datagrams, checksums and all
    with open(out["pcap"], "rb") as f:
        frames = [dpkt.ethernet.Ethernet(buf) for _ts, buf in dpkt.pcap.Reader(f)]
    assert len(frames) == len(recorded) == r.devices.lidar.counters["datagrams"]
    for e, m in zip(frames[:200], recorded[:200], strict=True):
        ip = e.data
        assert bytes(ip.data.data) == m.data and ip.data.sport == m.port
        header = bytearray(bytes(ip)[: ip.hl * 4])
        header[10:12] = b"\0\0"
        assert ip.sum == dpkt.in_cksum(bytes(header))
    ours = read_udp(out["pcap"])
    assert [u.payload for u in ours[:500]] == [m.data for m in recorded[:500]]
    # candump: every frame both ways, log2asc (can-utils) converts each
    cans = [
        CanFrame.FromString(i.data)
        for i in reading.scan(path)
        if i.topic in (RAW_TOPICS["can_rx"], RAW_TOPICS["can_tx"])
    ]
    lines = out["candump"].read_text().splitlines()
    assert len(lines) == len(cans)
    stamps = [float(ln.split()[0].strip("()")) for ln in lines]
    assert stamps == sorted(stamps)
    assert Counter(ln.split()[2].split("#")[0] for ln in lines) == Counter(
        f"{c.id:03X}" for c in cans
    )
    if shutil.which("log2asc"):
        asc = subprocess.run(
            ["log2asc", "-I", str(out["candump"]), "can0"],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert asc.returncode == 0, asc.stderr
        rows = [ln for ln in asc.stdout.splitlines() if " Rx " in ln]
        assert len(rows) == len(cans)
    # nmea: each sentence parses with pynmea2 (checksums checked), the times rise
    text = out["nmea"].read_text().splitlines()
    sentences = [ln for ln in text if not ln.startswith("#")]
    assert len(sentences) > 1000
    for s in sentences:
        pynmea2.parse(s, check=True)
    times = [float(ln.split()[2]) for ln in text if ln.startswith("# t_s")]
    assert times == sorted(times) and len(times) > 100


def test_the_foxglove_layout_names_recorded_topics(field1):
    from pathlib import Path

    path, _ = field1
    layout = json.loads((Path(__file__).parents[2] / "docs" / "foxglove-layout.json").read_text())
    named = set()

    def walk(x):  # a 3D panel's "topics" keys, "...Topic..." values, plots' message paths
        if isinstance(x, dict):
            for k, v in x.items():
                if k == "topics" and isinstance(v, dict):
                    named.update(v)
                elif "topic" in k.lower() and isinstance(v, str):
                    named.add(v)
                elif k == "value" and isinstance(v, str):
                    named.add(v.split(".")[0])
                walk(v)
        elif isinstance(x, list):
            for v in x:
                walk(v)

    walk(layout["configById"])
    topics = set(reading.info(path).by_topic)
    assert named and named <= topics, named - topics
    panels = set(layout["configById"])
    assert {p for p in json.dumps(layout["layout"]).split('"') if "!" in p} == panels


def test_an_operators_mark_is_accepted_and_recorded(tmp_path):
    path = tmp_path / "mark.mcap"
    r, _ = record(path, duration_s=4.0, commands=((2.0, "mark"),))
    marks = [x for x in r.results if x.command == "mark"]
    assert len(marks) == 1 and marks[0].accepted and "marked" in marks[0].reason
    recorded = [json.loads(i.data) for i in reading.scan(path) if i.topic == "mower/commands"]
    assert [c["command"] for c in recorded] == ["mark"] and 2.0 <= recorded[0]["t_s"] < 2.1
    assert replay(path).matched


def test_a_record_file_it_cannot_write_is_bad_usage(tmp_path):
    target = tmp_path / "no-such-dir" / "run.mcap"
    out = subprocess.run(
        [sys.executable, "-m", "mower_ctl.cli", "--sim", "--record", str(target)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 2 and "--record" in out.stderr and "no-such-dir" in out.stderr
    assert "Traceback" not in out.stderr


def test_a_block_is_recorded_with_its_map_and_replays_bit_for_bit(tmp_path):
    """``mower-ctl --sim --map FILE --record``: the file holds the map as read and its hash,
    and the replay plans the same block from it and matches every tick, over the first
    pass, its turn and into the second. A --set of a mission parameter plans another block:
    refused by name, not replayed wrong. (--record with --map was ignored before.)"""
    import hashlib

    from tests.datafiles import data_file

    path, block = tmp_path / "block.mcap", data_file("maps", "test_block.geojson")
    cli = [sys.executable, "-m", "mower_ctl.cli"]
    run = [*cli, "--sim", "--lockstep", "--map", str(block), "--duration", "25"]
    out = subprocess.run([*run, "--record", str(path)], capture_output=True, text=True,
                         timeout=300)  # fmt: skip
    assert "Traceback" not in out.stderr and path.stat().st_size > 0, out.stderr[-2000:]
    meta = reading.run_metadata(reading.info(path))
    assert meta["map_sha256"] == hashlib.sha256(block.read_bytes()).hexdigest()
    assert meta["map_geojson"] == block.read_text(encoding="utf-8")
    assert len(meta["plan_digest"]) == 64 and json.loads(meta["resume_json"]) is None
    rep = replay(path)
    assert rep.ticks >= 1200 and rep.ticks_matched == rep.ticks, rep.first_difference
    import math

    ticks = [json.loads(i.data) for i in reading.scan(path) if i.topic == "mower/tick"]
    yaws = [t["pose"][2] for t in ticks if t["pose"] and t["pose"][2] is not None]
    turned = abs(math.remainder(yaws[-1] - yaws[0], 2 * math.pi))
    assert turned > math.radians(150)  # the first pass, its headland turn, the second pass
    bad = subprocess.run([*cli, "replay", str(path), "--set", "mission.cut_width_m=0.5"],
                         capture_output=True, text=True, timeout=300)  # fmt: skip
    assert bad.returncode == 1 and "plans differently" in bad.stderr, bad.stderr[-2000:]
    assert "Traceback" not in bad.stderr


def test_replay_refuses_bad_input_by_name(field1, tmp_path):
    path, _ = field1
    cli = [sys.executable, "-m", "mower_ctl.cli", "replay"]
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    out = subprocess.run([*cli, str(empty)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 1 and "empty.mcap: not an MCAP file (too short)" in out.stderr
    for arg, words in (
        ("safety.intrusion_zone.x_max_m=abc", "--set on the recorded configuration: safety."),
        ("safety.no_such_key=1", "--set safety.no_such_key: no such key"),
        ("nonsense", "KEY=VALUE"),
    ):
        out = subprocess.run(
            [*cli, str(path), "--set", arg], capture_output=True, text=True, timeout=120
        )
        assert out.returncode == 2 and words in out.stderr, (arg, out.stderr)


def test_a_blocks_metadata_that_is_not_right_is_refused_by_name():
    """A recording's map or progress record that cannot be read is the file's fault: a
    RecordingError naming the key (exit 1), never a traceback or a bad-usage exit."""
    from mower_ctl.mission.geomap import map_from_text
    from mower_ctl.mission.plan import plan_mission
    from mower_ctl.recording.reading import RecordingError
    from mower_ctl.recording.replay import block_navigator
    from tests.datafiles import data_file

    text = data_file("maps", "test_block.geojson").read_text(encoding="utf-8")
    digest = plan_mission(map_from_text(text, "m"), CFG.mission, CFG.drives.track_width_m).digest
    good = {"map_geojson": text, "plan_digest": digest, "resume_json": "null"}
    assert block_navigator(good, CFG).plan.digest == digest
    record = {"digest": digest, "leg": "pass", "pass": 1, "passes_done": [0]}
    nav = block_navigator(good | {"resume_json": json.dumps(record)}, CFG)
    assert nav.passes_done == [0] and nav.pass_index == 1
    for bad, key in (
        ({"map_geojson": "{not json"}, "map_geojson"),
        ({"map_geojson": json.dumps({"type": "FeatureCollection", "features": []})}, "map_geojson"),
        ({"resume_json": "{bad"}, "resume_json"),
        ({"resume_json": "{}"}, "resume_json"),
        ({"resume_json": json.dumps(record | {"digest": "0" * 64})}, "resume_json"),
    ):
        with pytest.raises(RecordingError, match=key):
            block_navigator(good | bad, CFG)
