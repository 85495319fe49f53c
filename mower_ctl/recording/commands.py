"""The command line of the black box: ``mower-ctl record info|export`` and ``mower-ctl
replay`` (their parsers are added to mower-ctl's by :func:`add_parsers`)."""

from __future__ import annotations

import argparse
import json
import sys

from mower_base.cmdline import EXIT_BAD_USAGE, EXIT_OK, EXIT_RUN_FAILED, add_command
from mower_base.params import ConfigError

RECORD_EPILOG = """\
record info FILE     what a recording holds; an unfinished one (SIGKILL, a power cut) is read
                     up to its last complete chunk, and info says how much it recovered
record export FILE   the raw streams for other tools: --pcap (Wireshark, VeloView),
                     --candump (can-utils candump -l log: canplayer, log2asc), --nmea (the
                     receiver's sentences with their times, for gpsfake)

exit codes:
  0    done
  1    the file could not be read as a recording (named, with why)
  2    bad usage
"""
REPLAY_EPILOG = """\
The recorded raw inputs go through the same drivers, fusion, perception, planner and
supervisor in lockstep on the recorded clock; each tick's decision and wheel targets are
compared with the recorded ones. --set replays open loop with changed parameters and reports
how the decisions change (holds and their reasons, slowed ticks, obstacles).

exit codes:
  0    every compared tick matched
  1    a tick differed (the first difference is printed), or the file could not be replayed
  2    bad usage: a --set key the recorded configuration lacks, a value it refuses
"""


def add_parsers(sub) -> None:
    rec = add_command(
        sub,
        "record",
        help="a recording: what it holds, its raw streams for other tools",
        description="Inspect or export an MCAP recording (docs/recording.md).",
        epilog=RECORD_EPILOG,
    )
    what = rec.add_subparsers(dest="record_command", required=True)
    i = add_command(what, "info", help="what a recording holds (finished or not)",
                    epilog=RECORD_EPILOG)  # fmt: skip
    i.add_argument("file", help="the recording (.mcap)")
    i.add_argument("--json", action="store_true", help="JSON on stdout")
    i.set_defaults(func=cmd_info)
    e = add_command(what, "export", help="the raw streams in other tools' formats",
                    epilog=RECORD_EPILOG)  # fmt: skip
    e.add_argument("file", help="the recording (.mcap)")
    e.add_argument("--pcap", metavar="OUT", help="the LiDAR's UDP datagrams (pcap)")
    e.add_argument("--candump", metavar="OUT", help="every CAN frame, both ways (candump -l)")
    e.add_argument("--nmea", metavar="OUT", help="the GNSS receiver's sentences, timestamped")
    e.add_argument("--can-channel", default="can0", help="the channel named in --candump")
    e.set_defaults(func=cmd_export)
    r = add_command(
        sub,
        "replay",
        help="replay a recording through the loop and compare each tick",
        description="Replay a recording through the controller (docs/recording.md).",
        epilog=REPLAY_EPILOG,
    )
    r.add_argument("file", help="the recording (.mcap)")
    r.add_argument("--from", dest="from_s", type=float, metavar="T", help="compare from T s")
    r.add_argument("--until", dest="until_s", type=float, metavar="T", help="stop after T s")
    r.add_argument("--json", action="store_true", help="JSON on stdout")
    r.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="replay with a changed parameter, open loop (repeatable): safety.x=1.5",
    )
    r.set_defaults(func=cmd_replay)


def _fail(msg: str, code: int) -> int:
    print(f"mower-ctl: {msg}", file=sys.stderr, flush=True)
    return code


def cmd_info(args: argparse.Namespace) -> int:
    from mower_ctl.recording.reading import RecordingError, format_info, info

    try:
        rec = info(args.file)
    except RecordingError as exc:
        return _fail(str(exc), EXIT_RUN_FAILED)
    print(json.dumps(rec.as_dict(), indent=2) if args.json else format_info(rec))
    return EXIT_OK


def cmd_export(args: argparse.Namespace) -> int:
    from mower_ctl.recording.export import export
    from mower_ctl.recording.reading import RecordingError

    outs = {k: getattr(args, k) for k in ("pcap", "candump", "nmea") if getattr(args, k)}
    if not outs:
        return _fail("record export: give --pcap OUT, --candump OUT or --nmea OUT", EXIT_BAD_USAGE)
    try:
        counts = export(args.file, outs, can_channel=args.can_channel)
    except RecordingError as exc:
        return _fail(str(exc), EXIT_RUN_FAILED)
    except OSError as exc:
        return _fail(f"record export: {exc}", EXIT_RUN_FAILED)
    for kind, n in counts.items():
        print(f"{kind}: {n} records -> {outs[kind]}")
    return EXIT_OK


def cmd_replay(args: argparse.Namespace) -> int:
    from mower_ctl.recording.reading import RecordingError
    from mower_ctl.recording.replay import format_report, parse_sets, replay

    try:
        sets = parse_sets(args.set)
        rep = replay(args.file, from_s=args.from_s, until_s=args.until_s, sets=sets)
    except (ValueError, ConfigError) as exc:
        if isinstance(exc, RecordingError):
            return _fail(str(exc), EXIT_RUN_FAILED)
        return _fail(str(exc), EXIT_BAD_USAGE)
    print(json.dumps(rep.as_dict(), indent=2) if args.json else format_report(rep))
    return EXIT_OK if rep.matched else EXIT_RUN_FAILED
