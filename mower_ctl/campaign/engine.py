"""Where a campaign's runs execute: a local process pool, or a Dask distributed cluster.

Both take the same picklable function of an orchard index (``run.run_orchard`` bound to the
campaign's settings) and return its results sorted by index, so what a campaign computes does
not depend on where it ran.

Local (:func:`run_local`): a process pool of ``workers`` processes (``spawn``: each worker
starts clean, whatever threads the parent has), at most ``workers`` runs in flight. A run
that raises is the function's own failed result (run.py); a worker process that dies (killed,
out of memory) breaks the pool: the runs in flight then are tried again in a new pool, each
alone, and the one whose worker dies alone is a failed result (``worker process died``); the
others go on.

Cluster (:func:`run_cluster`): a Dask ``Client`` on the scheduler's address; every index is
one task. Dask itself moves a task off a worker that dies, up to its
``distributed.scheduler.allowed-failures``; a task that still fails is a failed result with
Dask's error. The workers must run the same mower-ctl (and its configuration's defaults) as
the client: a campaign is reproducible only on one version.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable, Iterable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool

Progress = Callable[[int, int], None]
CONNECT_TIMEOUT_S = 10.0


class ClusterError(Exception):
    """The scheduler could not be reached, or Dask is not installed."""


def failed(index: int, error: str) -> dict:
    """The result of a run that produced none of its own."""
    return {"index": index, "success": False, "reason": "error", "error": error}


def _by_index(results: Iterable[dict]) -> list[dict]:
    return sorted(results, key=lambda r: r["index"])


def run_local(
    fn: Callable[[int], dict],
    indices: list[int],
    workers: int,
    progress: Progress | None = None,
) -> list[dict]:
    """``fn`` of every index on a pool of ``workers`` processes; results sorted by index."""
    ctx = multiprocessing.get_context("spawn")
    todo, suspects = list(indices), []
    done: dict[int, dict] = {}
    while todo or suspects:
        with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
            for i in suspects:  # alone, so that a death names its run
                if _drain(pool, fn, [i], 1, done, len(indices), progress):
                    done[i] = failed(i, "worker process died while running this orchard")
                    break
            suspects = [i for i in suspects if i not in done]
            if not suspects:
                suspects = _drain(pool, fn, todo, workers, done, len(indices), progress)
                todo = [i for i in todo if i not in done and i not in suspects]
    return _by_index(done.values())


def _drain(pool, fn, todo, workers, done, total, progress) -> list[int]:
    """Run ``todo`` on ``pool``, ``workers`` at a time, into ``done``; if a worker process
    died, the pool is broken: the runs then in flight (one of them killed it), else []."""
    queue = list(todo)
    flying: dict[Future, int] = {}
    while queue or flying:
        while queue and len(flying) < workers:
            try:
                flying[pool.submit(fn, queue[0])] = queue[0]
            except BrokenProcessPool:  # it broke since the last wait
                return list(flying.values())
            queue.pop(0)
        finished, _ = wait(flying, return_when=FIRST_COMPLETED)
        broken = False
        for fut in finished:
            i = flying[fut]
            try:
                done[i] = fut.result()
            except BrokenProcessPool:
                broken = True
                continue
            except Exception as exc:  # noqa: BLE001 - fn failed outside its own guard
                done[i] = failed(i, f"{type(exc).__name__}: {exc}")
            del flying[fut]
            if progress is not None:
                progress(len(done), total)
        if broken:
            return list(flying.values())
    return []


def run_cluster(
    fn: Callable[[int], dict],
    indices: list[int],
    address: str,
    progress: Progress | None = None,
) -> list[dict]:
    """``fn`` of every index as tasks on the Dask cluster at ``address``; results sorted by
    index. ClusterError when Dask is missing or the scheduler does not answer."""
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise ClusterError(
            "--scheduler needs Dask distributed: pip install 'mower-ctl[cluster]'"
        ) from None
    try:
        client = Client(address, timeout=CONNECT_TIMEOUT_S, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        raise ClusterError(f"--scheduler {address}: {exc}") from None
    done: dict[int, dict] = {}
    with client:
        futures = client.map(fn, indices, pure=False)
        index_of = {f.key: i for f, i in zip(futures, indices, strict=True)}
        for fut in as_completed(futures, loop=client.loop):
            i = index_of[fut.key]
            if fut.status == "finished":
                done[i] = fut.result()
            else:
                exc = fut.exception()
                done[i] = failed(i, f"{type(exc).__name__}: {exc}")
            fut.release()
            if progress is not None:
                progress(len(done), len(indices))
    return _by_index(done.values())
