"""Where batch work runs: this process, a local Dask cluster, or a Dask scheduler (``--scheduler ADDRESS``).

One seam for every batch command (``simulate --monte-carlo``, ``tune``, the batch ``report``)::

    from tricopter_gcs.parallel import map_chunks
    res = map_chunks(fn, items, chunk_size=50, scheduler=None | "local:4" | "tcp://10.0.0.5:8786",
                     progress=bar.update)
    res.results   # fn(item) for every item, in the order of ``items``
    res.info      # where it ran: scheduler, workers (tasks each), tasks, tasks and items retried, workers lost

``fn`` must be a top-level function (or a ``functools.partial`` of one) of picklable arguments, importable on the
workers (the workers run the same tricopter-gcs). ``items`` are cut into chunks of ``chunk_size``; one chunk is
one Dask task, so a chunk should take long enough (~0.1 s or more) that the scheduler is not the bottleneck.
``batched=True`` calls ``fn(chunk)`` once per chunk instead (``res.results`` is then one entry per chunk), for
work that is vectorised over a chunk.

- ``scheduler=None``: the chunks run here, one after the other, in this process. Dask is not imported.
- ``"local:N"``: a Dask cluster of N worker processes (one thread each) on 127.0.0.1 is started and stopped.
- any other address (``tcp://host:port``, ``tls://...``): an existing Dask scheduler and its workers.

Without a scheduler the batch ``report`` runs one log per task in a pool of local processes instead
(:func:`map_processes`, ``--workers N``; no Dask).

A worker that dies takes its running tasks with it; the scheduler runs them again elsewhere (up to
``distributed.scheduler.allowed-failures`` times, Dask's default 3), so no item is lost. The count of tasks run
again comes from the scheduler's own record (its ``remove-worker`` events), not from a guess.

On a Dask worker each task runs with one numba thread: in Dask one worker thread is one core
(``dask worker --nthreads`` sets how many a machine gives), so a worker's tasks never oversubscribe its cores.
"""
from __future__ import annotations

import logging
import re
import sys
import time
import uuid
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

from tricopter_gcs.errors import InputError, LinkError, cut

__all__ = ["MapResult", "Executor", "map_chunks", "map_processes", "parse_scheduler", "describe", "lean_environment", "LEAN_CONFIG",
           "SCHEDULER_HELP"]

SCHEDULER_HELP = ("run on a Dask cluster: local:N starts N worker processes on this machine, tcp://HOST:PORT uses "
                  "a running Dask scheduler (needs: pip install 'tricopter-gcs[cluster]'); default: this machine")
INSTALL_HINT = "pip install 'tricopter-gcs[cluster]'"
#: seconds to wait for the scheduler to answer, and for a first worker to join it
CONNECT_TIMEOUT_S = 10.0
#: Dask settings for ``local:N`` clusters. Dask's defaults sample every worker thread's stack every 10 ms (the
#: dashboard's profiler), check event loops every 20 ms and memory every 100 ms: on 2 busy cores that costs ~10 %
#: of the runs' CPU time; with these it is ~2 % (benchmarks/bench_cluster.py). For workers you start yourself, the
#: same as environment variables: :func:`lean_environment`.
LEAN_CONFIG = {
    "distributed.worker.profile.enabled": False,
    "distributed.worker.memory.monitor-interval": "1s",
    "distributed.admin.system-monitor.interval": "2s",
    "distributed.admin.tick.interval": "1s",
    "distributed.scheduler.work-stealing-interval": "1s",
}
#: a Dask scheduler address; the port is required (Dask has no default for tcp:// and raises ValueError)
_ADDRESS = re.compile(r"^(?:(tcp|tls|inproc|ucx|ws|wss)://)?[^\s/:]+:(\d{1,5})$")


@dataclass(frozen=True)
class MapResult:
    results: list
    info: dict = field(default_factory=dict)


def parse_scheduler(value: str | None) -> tuple[str, Any]:
    """``None`` -> ("here", None); ``local:N`` -> ("local", N); an address -> ("address", value).
    Raises InputError naming the value otherwise."""
    if value is None:
        return "here", None
    v = value.strip()
    if v.startswith("local"):
        m = re.fullmatch(r"local:(\d{1,4})", v)
        if not m or int(m.group(1)) < 1:
            raise InputError(f"--scheduler {cut(value)}: expected local:N with N >= 1 worker processes")
        return "local", int(m.group(1))
    m = _ADDRESS.match(v)
    if not m or not 0 < int(m.group(2)) <= 65535:
        raise InputError(f"--scheduler {cut(value)}: expected local:N or a Dask scheduler address like "
                         "tcp://HOST:PORT (port 1..65535)")
    return "address", v


def lean_environment() -> dict[str, str]:
    """:data:`LEAN_CONFIG` as the ``DASK_...`` environment variables that ``dask scheduler`` and ``dask worker``
    read."""
    return {"DASK_" + k.upper().replace(".", "__").replace("-", "_"): str(v) for k, v in LEAN_CONFIG.items()}


def _probe(address: str) -> None:
    """A tcp:// scheduler that refuses the connection fails now, not after Dask's connect timeout."""
    import socket

    m = re.fullmatch(r"(?:tcp://)?([^\s/:]+):(\d+)", address)
    if m is None:
        return  # another protocol, or Dask's default port: let Dask connect
    with socket.create_connection((m.group(1), int(m.group(2))), timeout=CONNECT_TIMEOUT_S):
        pass


def _apply(fn: Callable, batched: bool, chunk: Sequence) -> Any:
    return fn(chunk) if batched else [fn(x) for x in chunk]


def _run_on_worker(fn: Callable, batched: bool, chunk: Sequence) -> tuple[Any, str]:
    """The Dask task: one chunk, plus the address of the worker that ran it."""
    from distributed import get_worker

    numba = sys.modules.get("numba")
    if numba is not None:  # one Dask thread = one core
        numba.set_num_threads(1)
    return _apply(fn, batched, chunk), get_worker().address


def _results(completed):
    """The (future, result) pairs; a chunk that took every worker it ran on down with it is a LinkError."""
    from distributed import KilledWorker

    try:
        yield from completed
    except KilledWorker as exc:
        raise LinkError(f"Dask gave up on a chunk after the workers running it died: {exc}") from None


def _chunks(items: Sequence, chunk_size: int) -> list[Sequence]:
    if chunk_size < 1:
        raise ValueError(f"chunk_size must be >= 1, got {chunk_size}")
    if not isinstance(items, (range, list, tuple)):
        items = list(items)
    return [items[a:a + chunk_size] for a in range(0, len(items), chunk_size)]


class Executor:
    """A place to run chunks, kept open across several maps (``tune`` maps twice on one cluster).

    ``with Executor(scheduler) as ex: ex.map_chunks(...)``; ``ex.info()`` sums every map made so far."""

    def __init__(self, scheduler: str | None = None) -> None:
        self.kind, self._arg = parse_scheduler(scheduler)
        self.scheduler = scheduler
        self._client = None
        self._cluster = None
        self.address: str | None = None
        self._tasks = 0
        self._per_worker: dict[str, int] = {}
        self._retried_tasks = 0
        self._retried_items = 0
        self._lost: list[str] = []
        self._workers_at_start: list[str] = []

    @property
    def client(self):
        """The ``distributed.Client`` (None when the work runs in this process)."""
        return self._client

    # -- connection -----------------------------------------------------------------------------------------------
    def __enter__(self) -> "Executor":
        if self.kind == "here":
            return self
        try:
            import distributed
        except ImportError:
            raise InputError(f"--scheduler {self.scheduler}: Dask is not installed; {INSTALL_HINT}") from None
        # Dask sets its loggers to INFO; follow the application's level instead (the CLI's -v)
        level = max(logging.getLogger().getEffectiveLevel(), logging.INFO)
        logging.getLogger("distributed").setLevel(level)
        try:
            if self.kind == "local":
                import dask

                with dask.config.set(LEAN_CONFIG):  # read by the scheduler and handed by each nanny to its worker
                    self._cluster = distributed.LocalCluster(
                        n_workers=self._arg, threads_per_worker=1, processes=True, host="127.0.0.1",
                        scheduler_port=0, silence_logs=logging.ERROR,
                        # no dashboard; the scheduler's HTTP endpoint (health) on a free loopback port, not 8787
                        scheduler_kwargs={"dashboard": False, "dashboard_address": "127.0.0.1:0"})
                self._client = distributed.Client(self._cluster, timeout=CONNECT_TIMEOUT_S)
            else:
                _probe(self._arg)
                self._client = distributed.Client(self._arg, timeout=CONNECT_TIMEOUT_S)
        except (OSError, TimeoutError) as exc:
            self.close()
            raise LinkError(f"--scheduler {self.scheduler}: cannot reach the Dask scheduler: {exc}") from None
        self.address = self._client.scheduler.address
        try:
            self._client.wait_for_workers(1, timeout=CONNECT_TIMEOUT_S)
        except TimeoutError:
            self.close()
            raise LinkError(f"--scheduler {self.scheduler}: no worker joined the scheduler within "
                            f"{CONNECT_TIMEOUT_S:g} s (start some with: dask worker {self.address})") from None
        if self.kind == "local":
            self._client.wait_for_workers(self._arg, timeout=CONNECT_TIMEOUT_S)
        self._workers_at_start = sorted(self._client.scheduler_info(n_workers=-1)["workers"])
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self._client is not None:
            self._client.close()
            self._client = None
        if self._cluster is not None:
            self._cluster.close()
            self._cluster = None

    # -- work -----------------------------------------------------------------------------------------------------
    def map_chunks(self, fn: Callable, items: Sequence, chunk_size: int,
                   progress: Callable[[int], None] | None = None, batched: bool = False) -> MapResult:
        chunks = _chunks(items, chunk_size)
        before = (self._tasks, dict(self._per_worker), self._retried_tasks, self._retried_items, len(self._lost))
        if self.kind == "here":
            outs = []
            for c in chunks:
                outs.append(_apply(fn, batched, c))
                if progress is not None:
                    progress(len(c))
            self._tasks += len(chunks)
            self._per_worker["this process"] = self._per_worker.get("this process", 0) + len(chunks)
        else:
            if self._client is None:
                raise RuntimeError("Executor.map_chunks outside its `with` block")
            outs = self._map_dask(fn, chunks, batched, progress)
        results = outs if batched else [r for out in outs for r in out]
        per_worker = {w: n - before[1].get(w, 0) for w, n in self._per_worker.items() if n - before[1].get(w, 0)}
        info = self._info(self._tasks - before[0], per_worker, self._retried_tasks - before[2],
                          self._retried_items - before[3], self._lost[before[4]:], chunk_size)
        return MapResult(results, info)

    def _map_dask(self, fn, chunks, batched, progress) -> list:
        from distributed import as_completed

        client = self._client
        token = uuid.uuid4().hex[:10]
        keys = [f"tricopter-gcs-{token}-{i}" for i in range(len(chunks))]
        index = {k: i for i, k in enumerate(keys)}
        futures = [client.submit(_run_on_worker, fn, batched, c, key=k, pure=False) for k, c in zip(keys, chunks)]
        outs: list = [None] * len(chunks)
        ran_on: list = [None] * len(chunks)
        try:
            for fut, (out, worker) in _results(as_completed(futures, with_results=True)):
                i = index[fut.key]
                outs[i], ran_on[i] = out, worker
                # release the result on the cluster: a worker lost later then costs no recomputation
                futures[i] = None
                fut.release()
                if progress is not None:
                    progress(len(chunks[i]))
        finally:
            live = [f for f in futures if f is not None]
            if live:
                client.cancel(live)
        for w in ran_on:
            self._per_worker[w] = self._per_worker.get(w, 0) + 1
        self._tasks += len(chunks)
        retried: set[str] = set()
        for _, msg in client.get_events("all"):
            if not isinstance(msg, dict) or msg.get("action") != "remove-worker":
                continue
            w = msg.get("worker")
            mine = {k for k in set(msg.get("processing-tasks") or ()) | set(msg.get("lost-computed-tasks") or ())
                    if k in index and ran_on[index[k]] != w}  # a result fetched from w before it went is not re-run
            if mine or w in self._workers_at_start:
                if w not in self._lost:
                    self._lost.append(w)
            retried |= mine
        self._retried_tasks += len(retried)
        self._retried_items += sum(len(chunks[index[k]]) for k in retried)
        return outs

    # -- reporting ------------------------------------------------------------------------------------------------
    def _info(self, tasks, per_worker, retried_tasks, retried_items, lost, chunk_size) -> dict:
        return {"scheduler": self.address, "cluster": self.scheduler or "this machine",
                "workers": dict(sorted(per_worker.items())), "workers_at_start": len(self._workers_at_start),
                "tasks": tasks, "chunk_size": chunk_size, "tasks_retried": retried_tasks,
                "items_retried": retried_items, "workers_lost": list(lost)}

    def info(self) -> dict:
        """Every map of this executor so far."""
        return self._info(self._tasks, self._per_worker, self._retried_tasks, self._retried_items, self._lost,
                          None)


def map_chunks(fn: Callable, items: Sequence, chunk_size: int, scheduler: str | None = None,
               progress: Callable[[int], None] | None = None, batched: bool = False) -> MapResult:
    """``fn`` over ``items`` in chunks, where ``scheduler`` says (see the module doc). Results in item order."""
    with Executor(scheduler) as ex:
        t0 = time.perf_counter()
        res = ex.map_chunks(fn, items, chunk_size, progress=progress, batched=batched)
        res.info["wall_time_s"] = time.perf_counter() - t0
        return res


def map_processes(fn: Callable, items: Sequence, workers: int | None = None) -> list:
    """``fn`` over ``items`` in a pool of local processes (``concurrent.futures``, no Dask): ``workers``
    processes (default the CPU count, at most one per item); 1 worker, or one item, runs in this process.
    Results in the order of ``items``."""
    import os
    from concurrent.futures import ProcessPoolExecutor

    n = workers or os.cpu_count() or 1
    if n <= 1 or len(items) <= 1:
        return [fn(x) for x in items]
    with ProcessPoolExecutor(max_workers=min(n, len(items))) as ex:
        return list(ex.map(fn, items))


def describe(info: dict, unit: str = "items") -> str:
    """One line for a terminal: where the work ran and what was retried."""
    workers = info.get("workers", {})
    if info.get("scheduler") is None:
        return f"ran on this machine ({info.get('tasks', 0)} chunks, in this process)"
    each = ", ".join(f"{w} {n}" for w, n in workers.items())
    how = "" if info["cluster"] == info["scheduler"] else f" ({info['cluster']})"
    line = (f"ran on {info['scheduler']}{how}: {len(workers)} worker{'s' if len(workers) != 1 else ''} ran "
            f"{info['tasks']} tasks ({each})")
    lost = info.get("workers_lost") or []
    if info.get("tasks_retried") or lost:
        line += (f"; {info['tasks_retried']} task{'s' if info['tasks_retried'] != 1 else ''} "
                 f"({info['items_retried']} {unit}) retried after "
                 f"{len(lost)} {'worker was' if len(lost) == 1 else 'workers were'} lost")
    else:
        line += "; none retried"
    return line
