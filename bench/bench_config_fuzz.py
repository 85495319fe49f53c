"""Configuration fuzz: mutations of the shipped files, counted by what they end in.

    .venv/bin/python bench/bench_config_fuzz.py [--n 100000] [--seed 0] [--workers 2]
                                                [--sim-every 200] [--log FILE]

Each mutation (``tests/unit/config_mutations.py``: one of config/sim.yaml, mower.yaml,
hil.yaml, planner.yaml or a paper scenario, with values replaced by extreme, boundary or
wrongly typed ones, tags, keys deleted, duplicated or added, deep nesting, aliases, long
lists, corrupted bytes) is loaded and validated as the command line does; what validates is
planned, and every ``--sim-every``-th also runs a 5 s lockstep simulation (configurations
on SocketCAN, mower.yaml and hil.yaml, are not simulated: this machine has no SocketCAN).

Printed: the counts of ConfigError / OK / traceback / hang, the share simulated, and one
line per traceback or hang with its seed (``mutate(random.Random(seed))`` replays it).
The goal is zero tracebacks and zero hangs. Each worker is a process of its own with a
memory limit (a mutation the generator itself fails to make is counted apart, as
``harness``); a case that outlives its bound (SIGALRM in the worker, and a kill from here
as the backstop for a stage stuck in C) counts as a hang, a worker that dies as a traceback.
"""

from __future__ import annotations

import argparse
import collections
import logging
import multiprocessing as mp
import os
import random
import resource
import signal
import sys
import time
from multiprocessing.connection import wait
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.unit import config_mutations as cm  # noqa: E402

MEMORY_LIMIT_BYTES = 6 << 30  # per worker (address space): a blow-up is a MemoryError
BACKSTOP_S = cm.LOAD_TIMEOUT_S + cm.PLAN_TIMEOUT_S + cm.SIM_TIMEOUT_S + 60


def _worker(conn, sim_every: int) -> None:
    logging.disable(logging.WARNING)
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_LIMIT_BYTES, MEMORY_LIMIT_BYTES))
    while True:
        seed = conn.recv()
        if seed is None:
            return
        try:
            m = cm.mutate(random.Random(seed))
        except Exception as exc:  # noqa: BLE001 - the generator's fault, not the product's
            conn.send((seed, "-", "-", (), "harness", "mutate", repr(exc)[:300], False))
            continue
        o = cm.outcome(m, simulate=sim_every > 0 and seed % sim_every == 0)
        conn.send((seed, m.kind, m.source.name, m.ops, o.result, o.stage, o.detail, o.simulated))


class Worker:
    def __init__(self, ctx, sim_every: int):
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_worker, args=(child, sim_every), daemon=True)
        self.proc.start()
        self.seed: int | None = None
        self.since = 0.0

    def give(self, seed: int) -> None:
        self.seed, self.since = seed, time.monotonic()
        self.conn.send(seed)

    def kill(self) -> None:
        self.proc.kill()
        self.proc.join()


def run(n: int, seed0: int, workers: int, sim_every: int, log) -> collections.Counter:
    ctx = mp.get_context("fork")
    pool = [Worker(ctx, sim_every) for _ in range(workers)]
    seeds = iter(range(seed0, seed0 + n))
    counts: collections.Counter = collections.Counter()
    kinds: collections.Counter = collections.Counter()
    t0, done, last = time.monotonic(), 0, 0.0

    def report(line: str) -> None:
        print(line, flush=True)
        if log:
            log.write(line + "\n")
            log.flush()

    try:
        for w in pool:
            w.give(next(seeds))
        busy = list(pool)
        while busy:
            ready = wait([w.conn for w in busy] + [w.proc.sentinel for w in busy], 5.0)
            now = time.monotonic()
            for w in list(busy):
                result = None
                if w.conn in ready:
                    try:
                        result = w.conn.recv()
                    except EOFError:
                        result = None
                if result is not None:
                    seed, kind, name, ops, res, stage, detail, simulated = result
                    counts[res] += 1
                    kinds[(kind, res)] += 1
                    counts["simulated"] += int(simulated)
                    if res in ("traceback", "hang", "harness"):
                        report(
                            f"{res.upper()} seed {seed} {name} {'+'.join(ops)} {stage}: {detail}"
                        )
                elif w.proc.sentinel in ready or now - w.since > BACKSTOP_S:
                    res = "hang" if w.proc.is_alive() else "traceback"
                    counts[res] += 1
                    why = "killed after the backstop" if res == "hang" else "the worker died"
                    report(f"{res.upper()} seed {w.seed}: {why} (exit {w.proc.exitcode})")
                    w.kill()
                    busy.remove(w)
                    pool.remove(w)
                    w = Worker(ctx, sim_every)
                    pool.append(w)
                    busy.append(w)
                else:
                    continue
                done += 1
                nxt = next(seeds, None)
                if nxt is None:
                    w.conn.send(None)
                    busy.remove(w)
                else:
                    w.give(nxt)
            if now - last > 60:
                last = now
                rate = done / max(now - t0, 1e-9)
                report(f"... {done}/{n} in {now - t0:.0f} s ({rate:.1f}/s): {dict(counts)}")
        for w in pool:
            w.proc.join(timeout=10)
    finally:  # a SIGTERM (SystemExit) or an error here: no worker outlives the run
        for w in pool:
            if w.proc.is_alive():
                w.kill()
    counts["seconds"] = int(time.monotonic() - t0)
    report("")
    report(
        f"configuration fuzz: {n} mutations from seed {seed0}, {workers} workers, "
        f"{counts['seconds']} s"
    )
    report(f"  ConfigError {counts['error']:>7}")
    report(f"  OK          {counts['ok']:>7}  (of them simulated 5 s: {counts['simulated']})")
    report(f"  traceback   {counts['traceback']:>7}")
    report(f"  hang        {counts['hang']:>7}")
    if counts["harness"]:
        report(f"  (mutations the generator failed to make: {counts['harness']})")
    for kind in ("config", "planner", "scenario"):
        report(
            f"  {kind:<9} error {kinds[(kind, 'error')]:>6}  ok {kinds[(kind, 'ok')]:>6}  "
            f"traceback {kinds[(kind, 'traceback')]}  hang {kinds[(kind, 'hang')]}"
        )
    return counts


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=100_000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    ap.add_argument("--sim-every", type=int, default=200, help="0: never simulate")
    ap.add_argument("--log", type=Path)
    args = ap.parse_args()
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(3))
    log = args.log.open("a") if args.log else None
    try:
        counts = run(args.n, args.seed, args.workers, args.sim_every, log)
    finally:
        if log:
            log.close()
    return 0 if counts["traceback"] == counts["hang"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
