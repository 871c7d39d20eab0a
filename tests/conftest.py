"""Test-session isolation for ROS 2, and a busy computer on demand.

Before anything imports rclpy, the session claims a ROS_DOMAIN_ID no other session on this
machine holds (an flock'ed file per id) and restricts discovery to localhost, so concurrent
test runs and a user's running graph never see each other. Every process a test starts is
ended by the `procs` fixture, whatever the outcome. The `busy` fixture runs N busy processes
of normal priority for the length of one test (a user's computer is never idle): a test
parametrized `@pytest.mark.parametrize('busy', [0, 1], indirect=True)` runs once idle and
once beside one.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import IO

import pytest

from fsm_msgs_py.commandline import one_blas_thread

# As every console entry does, before numpy loads: the tests then compute what the tools
# compute, in-process and on Dask workers (one BLAS thread each) alike.
one_blas_thread()


def _claim_domain() -> tuple[int, IO[str]]:
    ids = list(range(10, 101))
    random.Random(os.getpid() ^ time.time_ns()).shuffle(ids)
    for domain in ids:
        handle = open(Path(tempfile.gettempdir()) / f'fsm-ros-domain-{domain}.lock', 'w')  # noqa: SIM115
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            continue
        return domain, handle
    msg = 'no free ROS_DOMAIN_ID in 10..100 for this test session'
    raise RuntimeError(msg)


DOMAIN_ID, _DOMAIN_LOCK = _claim_domain()
os.environ['ROS_DOMAIN_ID'] = str(DOMAIN_ID)
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.pop('ROS_STATIC_PEERS', None)
os.environ.setdefault('RCUTILS_LOGGING_BUFFERED_STREAM', '0')
os.environ.setdefault('MPLBACKEND', 'Agg')


def pytest_report_header() -> str:
    return f'ROS_DOMAIN_ID={DOMAIN_ID} ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST'


BIN = Path(sys.executable).parent


class Processes:
    """Starts processes in their own process group and always ends them."""

    def __init__(self, logdir: Path) -> None:
        self.logdir = logdir
        self.started: list[tuple[subprocess.Popen[bytes], Path]] = []

    def start(
        self, argv: Sequence[str], *, name: str | None = None, **kwargs: object
    ) -> subprocess.Popen[bytes]:
        exe = argv[0]
        if not os.path.isabs(exe) and (BIN / exe).exists():
            argv = [str(BIN / exe), *argv[1:]]
        label = name or Path(argv[0]).name
        log = self.logdir / f'{label}-{len(self.started)}.log'
        handle = open(log, 'wb')  # noqa: SIM115
        proc = subprocess.Popen(
            list(argv), stdout=handle, stderr=subprocess.STDOUT, start_new_session=True, **kwargs
        )
        handle.close()
        self.started.append((proc, log))
        return proc

    def output(self, proc: subprocess.Popen[bytes]) -> str:
        for p, log in self.started:
            if p is proc:
                return log.read_text(errors='replace')
        return ''

    def stop(
        self, proc: subprocess.Popen[bytes], sig: int = signal.SIGINT, timeout: float = 10.0
    ) -> int:
        if proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, sig)
            try:
                proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(timeout=5)
        return proc.returncode

    def stop_all(self) -> None:
        for proc, _ in reversed(self.started):
            self.stop(proc)
            # Children that outlived their leader (a launcher's nodes) go too.
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)


@pytest.fixture
def procs(tmp_path: Path) -> Iterator[Processes]:
    group = Processes(tmp_path)
    try:
        yield group
    finally:
        group.stop_all()


#: What keeps a core busy: a process of normal priority that never sleeps.
BUSY_LOOP = 'while True: pass'


@pytest.fixture
def busy(request: pytest.FixtureRequest) -> Iterator[int]:
    """`request.param` (default 0) busy processes for the length of the test."""
    count = int(getattr(request, 'param', 0))
    hogs = [subprocess.Popen([sys.executable, '-c', BUSY_LOOP]) for _ in range(count)]
    try:
        yield count
    finally:
        for hog in hogs:
            hog.kill()
            hog.wait(timeout=5)
