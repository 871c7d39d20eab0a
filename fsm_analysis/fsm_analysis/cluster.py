"""Where a study's tasks run: in this process (the default) or on a Dask distributed cluster.

A study splits its work into independent tasks (lane chunks) and hands them to a `Backend`;
the backend returns the results in task order whatever order they finish in, so a study
gives the same numbers on every backend. `--cluster local:N` starts a local cluster of N
single-threaded worker processes for the length of the job; `--cluster ADDRESS` connects to
a running scheduler (`dask scheduler` on one machine, `dask worker ADDRESS` on the others,
each with this suite installed). Dask is imported only when a cluster is asked for.
"""

from __future__ import annotations

import functools
import logging
import os
import re
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, Protocol, TypeVar

from fsm_analysis.errors import ClusterError

T = TypeVar('T')
R = TypeVar('R')
S = TypeVar('S')
#: Called with (task index, its result) as each task finishes.
Done = Callable[[int, Any], None]

_ADDRESS = re.compile(r'^(?:(?:tcp|tls|ws|wss|ucx)://)?[A-Za-z0-9_.\-]+:\d{1,5}$')
#: Seconds to wait for a scheduler before giving up with a one-line error.
CONNECT_TIMEOUT_S = 10.0
#: Dask configuration of the workers of a local cluster (a remote one: the environment
#: variable `DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED=False` where each worker starts).
WORKER_CONFIG = {'distributed.worker.profile.enabled': False}
#: Environment of a local cluster's worker processes (set before they start).
PRE_SPAWN = 'distributed.nanny.pre-spawn-environ'


class Backend(Protocol):
    """Runs `fn` on every task; results in task order."""

    @property
    def name(self) -> str:
        """What the run reports it ran on."""
        ...

    def map(self, fn: Callable[[T], R], tasks: Sequence[T], done: Done | None = None) -> list[R]:
        """`[fn(t) for t in tasks]`, wherever they run."""
        ...

    def map_with(
        self, fn: Callable[[S, T], R], shared: S, tasks: Sequence[T], done: Done | None = None
    ) -> list[R]:
        """`[fn(shared, t) for t in tasks]`: `shared` (a large input every task reads) is
        sent to each worker once, not with every task."""
        ...


@dataclass(frozen=True, kw_only=True)
class InProcess:
    """The tasks one after the other in this process."""

    name: str = 'in-process'

    def map(self, fn: Callable[[T], R], tasks: Sequence[T], done: Done | None = None) -> list[R]:
        """Run each task here."""
        out: list[R] = []
        for i, task in enumerate(tasks):
            out.append(fn(task))
            if done is not None:
                done(i, out[-1])
        return out

    def map_with(
        self, fn: Callable[[S, T], R], shared: S, tasks: Sequence[T], done: Done | None = None
    ) -> list[R]:
        """Run each task here, with `shared`."""
        return self.map(functools.partial(fn, shared), tasks, done)


class DaskBackend:
    """The tasks on a `dask.distributed` client's workers."""

    def __init__(self, client: Any, *, name: str) -> None:
        self.client = client
        self._name = name

    @property
    def name(self) -> str:
        """The cluster as given (`local:N` or its address)."""
        return self._name

    def map(self, fn: Callable[[T], R], tasks: Sequence[T], done: Done | None = None) -> list[R]:
        """Submit every task, collect as they finish, return them in task order."""
        # pure=False: two equal tasks are still two runs (a task is not a cache key).
        return self._collect(self.client.map(fn, list(tasks), pure=False), done)

    def map_with(
        self, fn: Callable[[S, T], R], shared: S, tasks: Sequence[T], done: Done | None = None
    ) -> list[R]:
        """`shared` goes to every worker once (`scatter`); the tasks refer to it."""
        handle = self.client.scatter(shared, broadcast=True, hash=False)
        try:
            futures = self.client.map(fn, [handle] * len(tasks), list(tasks), pure=False)
            return self._collect(futures, done)
        finally:
            handle.release()

    @staticmethod
    def _collect(futures: list[Any], done: Done | None) -> list[Any]:
        """The futures' results in task order, `done` called as each finishes."""
        as_completed = _distributed().as_completed
        index = {f.key: i for i, f in enumerate(futures)}
        out: list[Any] = [None] * len(futures)
        for fut, result in as_completed(futures, with_results=True):
            i = index[fut.key]
            out[i] = result
            if done is not None:
                done(i, result)
        return out


def _distributed() -> Any:
    """`dask.distributed`, imported on first use (it ships no type hints)."""
    try:
        import distributed
    except ImportError as exc:  # pragma: no cover - dask is a dependency
        msg = f'--cluster needs dask.distributed: {exc}'
        raise ClusterError(msg) from exc
    return distributed


@dataclass(frozen=True, kw_only=True)
class ClusterSpec:
    """`local:N` (local_workers = N) or a scheduler address."""

    local_workers: int | None = None
    address: str | None = None

    def __str__(self) -> str:
        if self.local_workers is not None:
            return f'local:{self.local_workers}'
        return self.address or 'in-process'


def parse_cluster(text: str) -> ClusterSpec:
    """`local:N` with N >= 1, or a scheduler address `[tcp://]host:port`."""
    value = text.strip()
    if value.startswith('local:'):
        n = value[len('local:') :]
        if not n.isdigit() or int(n) < 1:
            msg = f'--cluster local:N needs a worker count N >= 1, got {text!r}'
            raise ClusterError(msg)
        return ClusterSpec(local_workers=int(n))
    if not _ADDRESS.match(value):
        msg = f'--cluster must be local:N or a scheduler address like tcp://host:8786, got {text!r}'
        raise ClusterError(msg)
    return ClusterSpec(address=value)


@contextmanager
def _environ_kept() -> Iterator[Callable[[], None]]:
    """Keep this process's environment: a Nanny writes its pre-spawn variables into the
    parent's `os.environ` (and leaves them there). numba re-reads `NUMBA_NUM_THREADS` at each
    compile and refuses a value other than the one its threads started with, and every later
    subprocess would inherit the workers' settings. Yields a restore function (also run on
    exit: a Nanny that restarts a worker writes them again)."""
    saved = dict(os.environ)

    def restore() -> None:
        for key in [k for k in os.environ if k not in saved]:
            del os.environ[key]
        for key, value in saved.items():
            if os.environ.get(key) != value:
                os.environ[key] = value

    try:
        yield restore
    finally:
        restore()


@contextmanager
def open_backend(spec: ClusterSpec | None) -> Iterator[Backend]:
    """The backend of `spec` (in-process for None); a local cluster is closed on exit."""
    if spec is None:
        yield InProcess()
        return
    dd = _distributed()
    import dask

    Client, LocalCluster = dd.Client, dd.LocalCluster
    if spec.local_workers is not None:
        # One thread per worker: numpy work holds the GIL between small operations, and one
        # BLAS thread per process keeps the sums in the same order as in-process. No worker
        # profiler: its 10-ms stack sampling made a Monte Carlo chunk 30-45 % slower. The
        # compiled engine's threads share the cores out (N workers x all cores oversubscribe).
        threads = max(1, (os.cpu_count() or 1) // spec.local_workers)
        with (
            dask.config.set({**WORKER_CONFIG, f'{PRE_SPAWN}.NUMBA_NUM_THREADS': str(threads)}),
            _environ_kept() as restore,
            LocalCluster(
                n_workers=spec.local_workers,
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
                silence_logs=logging.ERROR,
            ) as cluster,
            Client(cluster) as client,
        ):
            restore()  # the workers are up: this process's own environment again
            yield DaskBackend(client, name=str(spec))
        return
    try:
        client = Client(spec.address, timeout=CONNECT_TIMEOUT_S)
    except (OSError, ValueError) as exc:
        msg = f'cannot reach the Dask scheduler at {spec.address}: {exc}'
        raise ClusterError(msg) from exc
    with client:
        yield DaskBackend(client, name=str(spec))
