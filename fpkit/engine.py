"""Where fpkit's per-building and per-floor work runs: in this process, or on a Dask cluster.

The stages that scale (``ingest``'s decoding, ``process``, the GP localizer's floor models,
``score``, ``simulate``'s sites) cut their work into independent units (a batch of upload
files, a building's floor, a site) and hand them to an engine's :meth:`Engine.map` /
:meth:`Engine.imap`. Both engines run the same function on the same units and return the
results in the order of the units, so the tables written are the same whichever engine ran:

- :class:`LocalEngine` (``engine="local"``, the default): one unit after another, here.
- :class:`DaskEngine` (``engine="dask"``): units as tasks on ``dask.distributed`` workers, a
  local cluster of ``workers`` processes (one thread each) or an existing cluster at
  ``scheduler`` (``"tcp://host:8786"``). The writer stays here: workers read their partition of
  the dataset from the shared file system and return results, and this process alone commits
  (the dataset's lock, :mod:`fpkit.io.dataset`).

Dask is an optional extra (``pip install "fpkit[dask]"``); nothing imports it unless a Dask
engine is asked for.

Examples
--------
>>> from fpkit.engine import open_engine
>>> with open_engine("local") as eng:
...     eng.map(abs, [-1, 2, -3])
[1, 2, 3]
"""

from __future__ import annotations

import logging
import os
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Sequence
from functools import partial
from typing import Any, TypeVar

import numpy as np

from fpkit.errors import EngineError  # noqa: F401 (re-exported)
from fpkit.progress import progress_bar

log = logging.getLogger(__name__)

T = TypeVar("T")
R = TypeVar("R")

ENGINES = ("local", "dask")

#: How often (s) a wait on a Dask unit checks that the cluster still has workers, and how long
#: (s) a local cluster may have none (a nanny restarts a crashed worker within a few seconds)
#: before the wait ends in an :class:`EngineError`.
POLL_S = 5.0
NO_WORKERS_S = 20.0


#: The libraries fpkit's units import: most of a unit's first-time cost on a new worker. A
#: command whose units need fewer names its own (``warm_up`` of :func:`open_engine`, e.g.
#: :data:`fpkit.localize.methods.WARM_UP`). Every module a unit imports inside its body, or needs
#: to unpickle its payload, belongs here (see :class:`DaskEngine`).
WARM_UP = ("numpy", "pandas", "pyarrow.parquet", "scipy.linalg", "scipy.signal", "scipy.spatial",
           "scipy.optimize")


def _warm_up(modules: Sequence[str] = WARM_UP) -> None:
    """Import ``modules`` and make the BLAS controller every unit uses (:func:`run_unit`):
    on a new worker, before its first unit."""
    import importlib
    for name in modules:
        try:
            importlib.import_module(name)
        except ImportError:
            pass
    from fpkit._threads import one_blas_thread
    with one_blas_thread():
        pass


def run_unit(fn: Callable[[T], R], item: T) -> R:
    """``fn(item)`` with numpy's BLAS on one thread, as every engine runs a unit.

    Dask workers run one thread each; holding the local engine's units to one BLAS thread too
    makes their floating-point results the same to the last bit (a multi-threaded BLAS sums in
    another order).
    """
    from fpkit._threads import one_blas_thread
    with one_blas_thread():
        return fn(item)


#: Units per worker that :meth:`Engine.map` makes of many small items (``batch=True``).
BATCHES_PER_WORKER = 3
#: ... and more where the items are many, about this many items per unit at most, so that a
#: unit's payload (and what waits in flight) does not grow with the number of items.
BATCH_ITEMS = 32


def _run_batch(fn: Callable[[T], R], items: list[T]) -> list[R]:
    """``[fn(item) for item in items]``: one unit of a batched :meth:`Engine.map`."""
    return [fn(item) for item in items]


def equal_cost_runs(n: int, cost: Sequence[float] | None, k: int) -> list[range]:
    """``range(n)`` cut into ``k`` runs of consecutive items of about equal total cost."""
    c = np.ones(n) if cost is None else np.maximum(np.asarray(cost, float), 0.0)
    if not c.sum() > 0:
        c = np.ones(n)
    # a run ends at the first item whose cumulative cost reaches its share
    cuts = np.searchsorted(np.cumsum(c), np.arange(1, k) * c.sum() / k, side="left") + 1
    edges = [0, *sorted({int(e) for e in cuts if 0 < e < n}), n]
    return [range(a, b) for a, b in zip(edges[:-1], edges[1:])]


def unit_place() -> str | None:
    """Where the calling unit runs: its Dask worker's address, or None (this process), for an
    engine's ``places`` (:meth:`Engine.imap`)."""
    import sys
    if "distributed" not in sys.modules:      # a worker has it imported; nothing else needs it
        return None
    from distributed import get_worker
    try:
        return get_worker().address
    except ValueError:                  # not in a worker
        return None


class _Runs(Sequence):
    """Runs of consecutive items (``groups``: ranges of positions), each made when it is
    indexed, so that a lazy sequence's items are built as their run is sent, not all at
    once (:meth:`Engine.map` with ``batch``)."""

    def __init__(self, items: Sequence, groups: list[range]):
        self.items, self.groups = items, groups

    def __len__(self) -> int:
        return len(self.groups)

    def __getitem__(self, j: int) -> list:
        return [self.items[i] for i in self.groups[j]]


class Engine:
    """Runs a function over units of work and returns results in the units' order."""

    name = "local"

    @property
    def workers(self) -> int:
        """How many units can run at once."""
        return 1

    def imap(self, fn: Callable[[T], R], items: Iterable[T], *, window: int | None = None,
             desc: str = "work", unit: str = "unit", progress: bool | None = False,
             total: int | None = None, places: Iterable[str | None] | None = None
             ) -> Iterator[R]:
        """``fn(item)`` for each item, yielded in the items' order.

        ``window`` bounds the units submitted but not yet yielded (memory: at most ``window``
        results wait here); default twice the workers. ``places`` (one per item, None: any):
        where each unit should run if it can, a :func:`unit_place` an earlier unit reported
        (e.g. where it left state for this one); a unit runs elsewhere if that place is gone.
        """
        for item in progress_bar(items, desc=desc, unit=unit, total=total, enabled=progress):
            yield run_unit(fn, item)

    def map(self, fn: Callable[[T], R], items: Sequence[T], *,
            cost: Sequence[float] | None = None, batch: bool = False, **kw) -> list[R]:
        """``[fn(item) for item in items]``, run by the engine (keywords as :meth:`imap`).

        ``items`` is read item by item as the units are sent, so a sequence that builds each
        item when it is indexed overlaps that work with the workers'. ``cost`` (a rough run
        time per item, any unit) lets a cluster start the costliest items first, so that the
        last ones to finish are short and the workers finish together. ``batch``: the items
        are small (tens of ms), so a cluster runs them in :data:`BATCHES_PER_WORKER` runs of
        consecutive items per worker (more, of about :data:`BATCH_ITEMS` items, where they
        are many), each one unit, rather than paying a task's overhead per item. The
        results are the same, in the items' order, either way.
        """
        if not isinstance(items, Sequence):
            items = list(items)
        n = len(items)
        if batch and self.workers > 1 and n > BATCHES_PER_WORKER * self.workers:
            runs = max(BATCHES_PER_WORKER * self.workers, -(-n // BATCH_ITEMS))
            groups = equal_cost_runs(n, cost, runs)
            kw.pop("places", None)
            done = self.map(partial(_run_batch, fn), _Runs(items, groups),
                            cost=None if cost is None else
                            [sum(float(cost[i]) for i in g) for g in groups], **kw)
            return [r for rs in done for r in rs]
        order = range(n) if cost is None or self.workers == 1 else \
            sorted(range(n), key=lambda i: -float(cost[i]))
        places = kw.pop("places", None)
        if places is not None:
            kw["places"] = [places[i] for i in order]
        out: list = [None] * n
        # items are read one by one as units are sent (a lazy sequence builds each when due)
        for i, r in zip(order, self.imap(fn, (items[i] for i in order), total=n, **kw)):
            out[i] = r
        return out

    def run_on_workers(self, fn: Callable[[], R]) -> dict[str, R]:
        """``fn()`` in every process that runs units (here: this one);
        ``{worker address: result}``."""
        return {"local": fn()}

    def close(self) -> None:
        """Release the engine's resources (a local cluster is shut down)."""

    def __enter__(self) -> Engine:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


class LocalEngine(Engine):
    """Every unit in this process, one after another (fpkit's default)."""


#: glibc malloc settings of a local cluster's workers. Dask sets MALLOC_TRIM_THRESHOLD_=65536
#: to hand memory back to the system early, which also fixes glibc's mmap threshold at 128 KiB:
#: every larger array is then mapped and unmapped afresh, and fpkit's units (pandas frames, GP
#: matrices) ran 1.3-1.9x slower on a worker than here. These values restore what glibc's
#: dynamic threshold settles at in this process (arrays up to 32 MiB from the heap, trimmed past
#: 128 MiB).
WORKER_MALLOC = {"MALLOC_MMAP_THRESHOLD_": str(32 * 2**20),
                 "MALLOC_TRIM_THRESHOLD_": str(128 * 2**20)}

#: Dask settings of a local cluster's workers. A worker runs its task in a thread beside its
#: event loop, and every wake-up of that loop slows the task: the statistical profiler samples
#: every 10 ms and the loop ticks every 20 ms, and a floor's GP fit ran 20-30% slower in a
#: worker than here (as it did here in a thread beside an asyncio loop waking every 20 ms).
#: fpkit's units are seconds long, so these diagnostics are coarsened; a cluster at
#: ``scheduler`` keeps its own settings.
WORKER_CONFIG = {"distributed.worker.profile.enabled": False,
                 "distributed.admin.tick.interval": "1s",
                 "distributed.admin.system-monitor.interval": "5s",
                 "distributed.worker.memory.monitor-interval": "1s"}


#: Dask settings of this process's side of a cluster (the client, and a local cluster's
#: scheduler, which runs here). Dask keeps the last 1,000 messages under 1 MB of every batched
#: connection for debugging, and fpkit's units are such messages: a floor's training matrix,
#: a chunk's readings. Kept, they grew this process by up to a gigabyte over a city's fit;
#: the log is off.
DRIVER_CONFIG = {"distributed.admin.low-level-log-length": 0}


class DaskEngine(Engine):
    """Units as tasks on a ``dask.distributed`` cluster.

    Parameters
    ----------
    workers : int, optional
        Worker processes of a new local cluster (one thread each, so that numpy's BLAS threads
        do not oversubscribe the cores); default the machine's cores.
    scheduler : str, optional
        Address of an existing cluster's scheduler (``tcp://host:8786``); its workers must
        import the same fpkit and see the dataset at the same path.
    memory_limit : str or int
        Per worker of a local cluster (Dask's ``"auto"``: the machine's memory shared out).
    timeout : str
        How long to try to reach ``scheduler`` (Dask's duration form, ``"10s"``).
    warm_up : sequence of str, optional
        The stage's modules: each new worker of a local cluster imports them before its first
        unit, and this process meanwhile, while the cluster starts (default: the workers
        import :data:`WARM_UP`, what every stage's units import, and this process nothing).

    Raises
    ------
    EngineError
        Dask is not installed, or the scheduler cannot be reached.
    """

    name = "dask"

    def __init__(self, workers: int | None = None, scheduler: str | None = None, *,
                 memory_limit: str | int = "auto", timeout: str = "10s",
                 warm_up: Sequence[str] | None = None):
        try:       # here, not in the starting thread: this process's imports go on meanwhile
            from distributed import Client
        except ImportError:
            raise EngineError("the Dask engine needs dask.distributed, which is not installed: "
                              'pip install "fpkit[dask]" (or use --engine local)') from None
        if workers is not None and workers < 1:
            raise EngineError(f"workers must be at least 1, not {workers}")
        self._cluster = None
        self._client = None
        self._warm: list = []
        self._starting: threading.Thread | None = None
        self._start_error: BaseException | None = None
        if scheduler:
            if workers is not None:
                log.info("--workers is ignored with --scheduler (the cluster has its own)")
            import dask
            try:
                with dask.config.set(DRIVER_CONFIG):
                    self._client = Client(scheduler, timeout=timeout, set_as_default=False)
            except (OSError, TimeoutError) as e:
                raise EngineError(f"cannot reach the Dask scheduler at {scheduler}: {e}") \
                    from None
        else:
            # the cluster starts in the background (about a second: the workers' processes
            # spawned, then their warm-up), while this process goes on with the command (its
            # imports, reading the data); the first use of the client waits for it
            n = workers or os.cpu_count() or 1
            modules = tuple(WARM_UP if warm_up is None else warm_up)
            self._starting = threading.Thread(
                target=self._start_local, args=(n, memory_limit, modules),
                name="fpkit-dask-start", daemon=True)
            self._starting.start()
            if warm_up is not None:
                # the stage's code has its driver's side here too (e.g. the M step of the
                # device transforms): its modules imported meanwhile, not on the way of its
                # first result (none of them is among what the cluster's start imports in
                # its thread)
                _warm_up(modules)
        self.scheduler = scheduler

    def _start_local(self, n: int, memory_limit, modules: tuple[str, ...]) -> None:
        """Start a local cluster of ``n`` workers and submit their warm-up (in the thread
        :meth:`__init__` starts; an error is kept for the client's first use)."""
        try:
            import dask
            from distributed import Client, LocalCluster
            # glibc reads its settings when a process starts: they must be in the environment
            # the workers are spawned with (Dask's pre-spawn environment), set for this
            # cluster's start only
            spawn_env = {**dask.config.get("distributed.nanny.pre-spawn-environ", {}),
                         **WORKER_MALLOC}
            with dask.config.set({"distributed.nanny.pre-spawn-environ": spawn_env,
                                  **WORKER_CONFIG, **DRIVER_CONFIG}):
                self._cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                             dashboard_address=":0", memory_limit=memory_limit,
                                             silence_logs=False)
                client = Client(self._cluster, set_as_default=False)
            # new workers import the libraries of fpkit's units now, while this process reads
            # its data, rather than inside their first units. The first unit is sent only once
            # they are done (see _ready): a worker unpickles a task in its event loop's thread
            # while the warm-up imports in its task thread, and two threads importing one
            # package with circular imports (scipy.spatial) can see it half-initialised and
            # fail, which kills the worker
            self._warm = [client.submit(_warm_up, modules, pure=False, workers=[w],
                                        allow_other_workers=False)
                          for w in client.scheduler_info()["workers"]]
            self._client = client
        except BaseException as e:      # raised where the client is first used
            self._start_error = e

    @property
    def client(self):
        """The cluster's ``distributed.Client`` (waits for a local cluster's start).

        Raises
        ------
        EngineError
            The local cluster could not start.
        """
        if self._client is None and self._starting is not None:
            self._starting.join()
            if self._start_error is not None:
                raise EngineError(f"the local Dask cluster did not start: "
                                  f"{self._start_error}") from self._start_error
        return self._client

    def _ready(self) -> None:
        """Wait for the new workers' warm-up (once), before the first unit is sent."""
        self.client                             # noqa: B018 (the cluster's start, first)
        warm, self._warm = self._warm, []
        for fut in warm:
            try:
                self._result(fut)
            except EngineError:
                raise
            except Exception as e:  # an import error is the unit's to report, not the warm-up's
                log.debug("warm-up of a worker failed: %s", e)
            finally:
                fut.release()

    def _result(self, fut) -> Any:
        """``fut.result()``, but a clear error, not a wait without end, if the local cluster
        has lost every worker (a worker that stops cleanly is not restarted by its nanny)."""
        idle_since = None
        warned = False
        while True:
            try:
                return fut.result(timeout=POLL_S)
            except TimeoutError:
                pass
            if self.client.scheduler_info().get("workers"):
                idle_since = None
                continue
            now = time.monotonic()
            if idle_since is None:
                idle_since = now
            if self._cluster is None:
                if not warned:
                    log.warning("no worker is connected to the Dask scheduler at %s; waiting "
                                "for one", self.scheduler)
                    warned = True
            elif now - idle_since >= NO_WORKERS_S:
                raise EngineError(
                    f"every worker of the local Dask cluster has stopped, for "
                    f"{now - idle_since:.0f} s, and none is restarting (the log above says "
                    f"why); no unit can run")

    @property
    def workers(self) -> int:
        info = self.client.scheduler_info()
        return max(1, sum(w.get("nthreads", 1) for w in info.get("workers", {}).values()))

    def imap(self, fn, items, *, window=None, desc="work", unit="unit", progress=False,
             total=None, places=None):
        window = max(1, window or 2 * self.workers)
        self._ready()
        pending: deque = deque()
        bar = progress_bar(iter(()), desc=desc, unit=unit, total=total, enabled=progress)
        update = getattr(bar, "update", None)
        places = iter(places) if places is not None else None
        try:
            for item in items:
                where = next(places, None) if places is not None else None
                pending.append(self.client.submit(
                    run_unit, fn, item, pure=False,
                    **({"workers": [where], "allow_other_workers": True} if where else {})))
                if len(pending) >= window:
                    yield self._take(pending, update)
            while pending:
                yield self._take(pending, update)
        finally:
            for f in pending:
                f.cancel()
            if hasattr(bar, "close"):
                bar.close()

    def _take(self, pending: deque, update) -> Any:
        fut = pending.popleft()
        try:
            return self._result(fut)
        finally:
            fut.release()
            if update is not None:
                update(1)

    def run_on_workers(self, fn: Callable[[], R]) -> dict[str, R]:
        """``fn()`` on every worker (e.g. its peak memory); ``{worker address: result}``."""
        return self.client.run(fn)

    def close(self) -> None:
        if self._starting is not None:
            self._starting.join()               # a cluster half started is closed too
        try:
            if self._client is not None:
                self._client.close()
        finally:
            if self._cluster is not None:
                self._cluster.close()

    def __repr__(self) -> str:
        where = self.scheduler or f"local cluster, {self.workers} workers"
        return f"DaskEngine({where})"


def open_engine(engine: str | Engine | None = "local", *, workers: int | None = None,
                scheduler: str | None = None, warm_up: Sequence[str] | None = None) -> Engine:
    """The engine named by ``engine`` (``"local"`` or ``"dask"``), or ``engine`` itself.

    ``scheduler`` implies ``"dask"``; ``warm_up``: what a new local cluster's workers import
    first (:class:`DaskEngine`). Use as a context manager: a local cluster is shut down
    when the block ends (an :class:`Engine` passed in is the caller's to close, and is returned
    wrapped so that leaving the block does not close it).

    Raises
    ------
    EngineError
        Unknown engine name, Dask missing, or the scheduler unreachable.
    """
    if isinstance(engine, Engine):
        return _Borrowed(engine)
    name = "dask" if scheduler else (engine or "local")
    if name == "local":
        if workers not in (None, 1):
            raise EngineError("--workers needs --engine dask (the local engine runs one unit at "
                              "a time)")
        return LocalEngine()
    if name == "dask":
        return DaskEngine(workers, scheduler, warm_up=warm_up)
    raise EngineError(f"unknown engine {engine!r}; engines: {', '.join(ENGINES)}")


class _Borrowed(Engine):
    """A caller's engine, used without being closed."""

    def __init__(self, inner: Engine):
        self.inner = inner
        self.name = inner.name

    @property
    def workers(self) -> int:
        return self.inner.workers

    def imap(self, fn, items, **kw):
        return self.inner.imap(fn, items, **kw)

    def run_on_workers(self, fn):
        return self.inner.run_on_workers(fn)

    def __repr__(self) -> str:
        return repr(self.inner)
