"""Where evaluation tasks run: in this process, in local worker processes, or as tasks on a
Dask distributed cluster (optional extra: ``pip install vtbench[dask]``).

Two ways: :func:`map_tasks` maps one function over independent items; :func:`run_units`
runs a graph of :class:`Unit` s (each waits for the units it depends on, and gets their
results), the most expensive chain first. Tasks receive trial folders by path (a cluster
must share the filesystem) and return their results to this process, which writes them. The
functions must be importable top-level functions so they can be pickled.
"""

from __future__ import annotations

import contextlib
import graphlib
import heapq
import os
import sys
from collections.abc import Callable, Hashable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

from vtbench.errors import VtbenchError
from vtbench.workers import init_worker, stop_pool

T = TypeVar("T")


def map_tasks(
    fn: Callable[..., Any],
    items: Sequence[T],
    *,
    workers: int = 1,
    dask_address: str | None = None,
    connect_timeout_s: float = 10.0,
) -> Iterator[tuple[T, Any]]:
    """Yield ``(item, fn(item))`` for every item, in completion order (serial: in order).
    ``connect_timeout_s``: how long to wait for the Dask scheduler."""
    if workers < 1:
        raise VtbenchError(f"--workers must be >= 1, got {workers}")
    if dask_address:
        yield from _on_dask(fn, items, dask_address, connect_timeout_s)
    elif workers > 1 and len(items) > 1:
        from concurrent.futures import as_completed

        with _local_pool(workers) as ex:
            futs = {ex.submit(fn, it): k for k, it in enumerate(items)}
            for f in as_completed(futs):
                yield items[futs[f]], f.result()
    else:
        for it in items:
            yield it, fn(it)


@contextlib.contextmanager
def _local_pool(workers: int) -> Iterator[Any]:
    """A ProcessPoolExecutor whose workers die with this process (:mod:`vtbench.workers`); left
    by an exception (Ctrl-C included) it ends its workers at once instead of running the queued
    tasks to the end."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    # fork on Linux, as by default there up to Python 3.13: init_worker needs the workers to be
    # children of this process (3.14's default, forkserver, would make them the server's). The
    # pool forks its workers at the first submit, from the thread that submits: the one running
    # the command (the parent-death signal is tied to that thread, vtbench.workers).
    ctx = multiprocessing.get_context("fork") if sys.platform.startswith("linux") else None
    ex = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=init_worker, initargs=(os.getpid(),))
    try:
        yield ex
    except BaseException:
        procs = list((getattr(ex, "_processes", None) or {}).values())
        ex.shutdown(wait=False, cancel_futures=True)
        stop_pool(procs)
        raise
    ex.shutdown(wait=True)


def _dask_client(address: str, timeout_s: float) -> Any:
    try:
        from distributed import Client
    except ImportError:
        raise VtbenchError("--dask needs the optional extra: pip install 'vtbench[dask]'") from None
    try:
        return Client(address, timeout=f"{timeout_s}s")
    except (OSError, TimeoutError) as e:
        raise VtbenchError(f"cannot connect to the Dask scheduler at {address!r}: {e}") from None


def _on_dask(fn: Callable[..., Any], items: Sequence[T], address: str,
             timeout_s: float = 10.0) -> Iterator[tuple[T, Any]]:
    client = _dask_client(address, timeout_s)
    from distributed import as_completed

    with client:
        futures = {client.submit(fn, it, pure=False): k for k, it in enumerate(items)}
        for fut in as_completed(list(futures)):
            yield items[futures[fut]], fut.result()


@dataclass
class Unit:
    """One task of a graph: ``fn(*args(results))``, where ``results`` maps each key of ``deps``
    to that unit's result. ``fn`` must be a picklable top-level function; ``args`` runs in this
    process when the unit becomes ready (it may read what an earlier ``on_done`` wrote).
    ``cost``: estimated seconds (ordering only). ``local``: run here, never on a worker.
    ``keep_result``: False for a unit whose dependents only wait for it (they get None).
    ``group``: ready units of a lower group start first (e.g. one trial's units before the
    next trial's, so that trials finish one after another); within a group, by cost ahead."""

    key: Any  # hashable, unique in the graph (e.g. a tuple)
    fn: Callable[..., Any]
    args: Callable[[Mapping[Hashable, Any]], tuple[Any, ...]]
    deps: tuple[Hashable, ...] = ()
    cost: float = 1.0
    local: bool = False
    keep_result: bool = True
    group: int = 0


OnUnit = Callable[[Unit, Any, str | None], None]  # (unit, result, error message or None)


def call_unit(fn: Callable[..., Any], args: tuple[Any, ...]) -> tuple[Any, str | None]:
    """``(fn(*args), None)``, or ``(None, message)`` when it raises a VtbenchError (the worker
    side of :func:`run_units`; any other exception is a bug and propagates)."""
    try:
        return fn(*args), None
    except VtbenchError as e:
        return None, str(e)


def critical_path(units: Sequence[Unit]) -> dict[Hashable, float]:
    """Per unit: its cost plus the costliest chain of units that depend on it (its "upward
    rank"): the order in which to start ready units so the longest chain is never left last."""
    by_key = {u.key: u for u in units}
    children: dict[Hashable, list[Hashable]] = {k: [] for k in by_key}
    for u in units:
        for d in u.deps:
            if d not in by_key:
                raise ValueError(f"unit {u.key!r} depends on unknown unit {d!r}")
            children[d].append(u.key)
    try:  # dependencies first
        order = list(graphlib.TopologicalSorter({u.key: u.deps for u in units}).static_order())
    except graphlib.CycleError as e:
        raise ValueError(f"dependency cycle through units {e.args[1]!r}") from None
    rank: dict[Hashable, float] = {}
    for key in reversed(order):
        rank[key] = by_key[key].cost + max((rank[c] for c in children[key]), default=0.0)
    return rank


def run_units(
    units: Sequence[Unit],
    on_done: OnUnit,
    *,
    workers: int = 1,
    dask_address: str | None = None,
    connect_timeout_s: float = 10.0,
    on_start: Callable[[Unit], None] | None = None,
) -> None:
    """Run every unit once its dependencies are done: serially here (``workers`` 1), on
    ``workers`` local processes, or on the Dask cluster at ``dask_address``; at most as many
    units at once as there are workers; of the ready units, those of the lowest ``group``
    first, and among them the one with the costliest chain ahead (:func:`critical_path`).

    ``on_done(unit, result, error)`` is called here for every unit as it finishes, before any
    unit depending on it starts (so it may write what they read). A unit whose ``fn`` raised a
    VtbenchError, or one of whose dependencies failed, is reported with the message (and, in
    the second case, never run). Results are the same whichever way: each unit sees only its
    dependencies' results. A result is dropped once every unit depending on it has started.
    """
    if workers < 1:
        raise VtbenchError(f"--workers must be >= 1, got {workers}")
    if not units:
        return
    g = _Graph(units, on_done, on_start)
    if dask_address:
        _run_on_dask(g, dask_address, connect_timeout_s)
    elif workers > 1:
        from concurrent.futures import FIRST_COMPLETED, wait

        with _local_pool(workers) as ex:
            g.drive(workers, lambda fn, args: ex.submit(call_unit, fn, args),
                    lambda fs: wait(fs, return_when=FIRST_COMPLETED)[0])
    else:
        while g.ready:
            u, fn, args = g.start_next()
            g.finish(u, *call_unit(fn, args))
    if g.n_finished < len(units):
        raise RuntimeError(f"run_units: {len(units) - g.n_finished} unit(s) never became ready")


class _Graph:
    """The bookkeeping of :func:`run_units`: what is ready, what waits, which results are kept."""

    def __init__(self, units: Sequence[Unit], on_done: OnUnit, on_start: Callable[[Unit], None] | None) -> None:
        self.rank = critical_path(units)
        self.order = {u.key: i for i, u in enumerate(units)}
        self.by_key = {u.key: u for u in units}
        self.on_done, self.on_start = on_done, on_start
        self.waiting = {u.key: len(set(u.deps)) for u in units}
        self.users: dict[Hashable, list[Hashable]] = {u.key: [] for u in units}
        for u in units:
            for d in set(u.deps):
                self.users[d].append(u.key)
        self.unreleased = {k: len(v) for k, v in self.users.items()}
        self.results: dict[Hashable, Any] = {}
        self.ready: list[tuple[int, float, int, Hashable]] = []
        self.settled: set[Hashable] = set()  # pushed ready or failed: never again
        self.n_finished = 0
        for u in units:
            if self.waiting[u.key] == 0:
                self._push(u.key)

    def _push(self, key: Hashable) -> None:
        self.settled.add(key)
        heapq.heappush(self.ready, (self.by_key[key].group, -self.rank[key], self.order[key], key))

    def _release(self, u: Unit) -> None:
        for d in set(u.deps):  # drop a result no unit still has to start with
            self.unreleased[d] -= 1
            if self.unreleased[d] == 0:
                self.results.pop(d, None)

    def start_next(self) -> tuple[Unit, Callable[..., Any], tuple[Any, ...]]:
        u = self.by_key[heapq.heappop(self.ready)[3]]
        if self.on_start is not None:
            self.on_start(u)
        args = u.args({d: self.results.get(d) for d in u.deps})
        self._release(u)
        return u, u.fn, args

    def finish(self, u: Unit, value: Any, error: str | None) -> None:
        self.n_finished += 1
        self.on_done(u, value, error)
        if error is None and self.users[u.key] and u.keep_result:
            self.results[u.key] = value
        for c in self.users[u.key]:
            if c in self.settled:
                continue
            if error is not None:
                self.settled.add(c)
                self._release(self.by_key[c])
                self.finish(self.by_key[c], None, error)
                continue
            self.waiting[c] -= 1
            if self.waiting[c] == 0:
                self._push(c)

    def drive(self, slots: int, submit: Callable[[Callable[..., Any], tuple[Any, ...]], Any],
              wait_any: Callable[[list[Any]], Any]) -> None:
        """Keep up to ``slots`` units running through ``submit(fn, args) -> future`` and
        ``wait_any(futures) -> the done ones``; local units run here."""
        running: dict[Any, Unit] = {}
        while self.ready or running:
            while self.ready and len(running) < slots:
                u, fn, args = self.start_next()
                if u.local:
                    self.finish(u, *call_unit(fn, args))
                else:
                    running[submit(fn, args)] = u
            if running:
                for f in sorted(wait_any(list(running)), key=lambda f: self.order[running[f].key]):
                    self.finish(running.pop(f), *f.result())


def _run_on_dask(g: _Graph, address: str, timeout_s: float) -> None:
    client = _dask_client(address, timeout_s)
    from distributed import wait

    with client:
        slots = max(1, sum(client.nthreads().values()))
        g.drive(slots, lambda fn, args: client.submit(call_unit, fn, args, pure=False),
                lambda fs: wait(fs, return_when="FIRST_COMPLETED").done)
