"""Real-time set-up of a node process, as ros2_control's `realtime_tools` does it.

Every node declares the `rt.*` parameters (`SPECS`); `fsm-launch --rt` sets them for the loop
nodes. After the node is built, `apply` puts every thread of the process (Fast DDS's receive
threads too) under the asked scheduling policy and priority, pins them to the asked CPUs,
locks the process's memory (`mlockall`, so no page fault stalls a sample) and, once start-up
garbage is collected, freezes what exists and raises the collector's thresholds so that a
collection does not land in the loop (`gc.freeze()`; `rt.gc: off` disables it).

A process that may not do what it is asked (no CAP_SYS_NICE, an `ulimit -r` below the
priority, a CPU that does not exist, a memlock limit) gets `NodeRuntimeError` with the reason
in one line, and the node does not start: running without the real-time set-up that was asked
for would be a silent lie about the timing. Linux only; no rclpy here.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import os
import resource
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Final, Literal

from fsm_msgs_py.paramspec import ParamSpec
from fsm_runtime.errors import NodeRuntimeError

Policy = Literal['other', 'fifo', 'rr']
GcMode = Literal['default', 'freeze', 'off']

_POLICIES: Final = {'other': os.SCHED_OTHER, 'fifo': os.SCHED_FIFO, 'rr': os.SCHED_RR}
#: Generation thresholds once frozen: young collections become rare and short (the loop
#: allocates little that lives), old ones practically never.
FROZEN_THRESHOLDS: Final = (50_000, 100, 1000)
_MCL_CURRENT: Final = 1
_MCL_FUTURE: Final = 2

SPECS: Final = (
    ParamSpec(
        name='rt.policy',
        default='other',
        description='Scheduling policy of every thread: other (normal), fifo or rr (real time)',
        choices=('other', 'fifo', 'rr'),
        read_only=True,
    ),
    ParamSpec(
        name='rt.priority',
        default=0,
        description='Real-time priority for fifo/rr (1-99; 0 with other)',
        min=0,
        max=99,
        read_only=True,
    ),
    ParamSpec(
        name='rt.cpus',
        default=(),
        description='CPUs the process may run on (empty: any)',
        read_only=True,
        items='int',
    ),
    ParamSpec(
        name='rt.lock_memory',
        default=False,
        description='mlockall(MCL_CURRENT | MCL_FUTURE): no page fault in the loop',
        read_only=True,
    ),
    ParamSpec(
        name='rt.gc',
        default='default',
        description=(
            'Garbage collector after start-up: default; freeze (gc.freeze(), high thresholds); '
            'off (disabled)'
        ),
        choices=('default', 'freeze', 'off'),
        read_only=True,
    ),
)


@dataclass(frozen=True, kw_only=True)
class RealtimeConfig:
    """What the `rt.*` parameters ask for (the default asks for nothing)."""

    policy: Policy = 'other'
    priority: int = 0
    cpus: tuple[int, ...] = ()
    lock_memory: bool = False
    gc: GcMode = 'default'

    def __post_init__(self) -> None:
        if self.policy not in _POLICIES:
            msg = f'rt.policy must be one of {", ".join(_POLICIES)}, got {self.policy!r}'
            raise NodeRuntimeError(msg)
        if self.policy == 'other' and self.priority != 0:
            msg = f'rt.priority {self.priority} needs rt.policy fifo or rr'
            raise NodeRuntimeError(msg)
        if self.policy != 'other' and not 1 <= self.priority <= 99:
            msg = f'rt.priority must be 1-99 with rt.policy {self.policy}, got {self.priority}'
            raise NodeRuntimeError(msg)
        if any(c < 0 for c in self.cpus):
            msg = f'rt.cpus must be CPU numbers >= 0, got {list(self.cpus)}'
            raise NodeRuntimeError(msg)
        if self.gc not in ('default', 'freeze', 'off'):
            msg = f'rt.gc must be default, freeze or off, got {self.gc!r}'
            raise NodeRuntimeError(msg)

    @property
    def requested(self) -> bool:
        """Anything beyond the defaults."""
        return self != RealtimeConfig()

    def describe(self) -> str:
        """One line for the log."""
        parts = [self.policy if self.policy == 'other' else f'{self.policy} {self.priority}']
        if self.cpus:
            parts.append(f'cpus {",".join(map(str, self.cpus))}')
        if self.lock_memory:
            parts.append('memory locked')
        if self.gc != 'default':
            parts.append(f'gc {self.gc}')
        return ', '.join(parts)


def config_from_params(values: Mapping[str, Any]) -> RealtimeConfig:
    """The config the `rt.*` parameter values ask for."""
    try:
        cpus = tuple(int(c) for c in values.get('rt.cpus') or ())
        return RealtimeConfig(
            policy=str(values.get('rt.policy', 'other')),  # type: ignore[arg-type]
            priority=int(values.get('rt.priority', 0)),
            cpus=cpus,
            lock_memory=bool(values.get('rt.lock_memory', False)),
            gc=str(values.get('rt.gc', 'default')),  # type: ignore[arg-type]
        )
    except (TypeError, ValueError) as exc:
        msg = f'invalid rt.* parameters: {exc}'
        raise NodeRuntimeError(msg) from exc


def _threads() -> list[int]:
    try:
        return [int(t) for t in os.listdir('/proc/self/task')]
    except OSError:
        return [0]


def _rtprio_limit() -> str:
    try:
        soft, _ = resource.getrlimit(resource.RLIMIT_RTPRIO)
    except (OSError, ValueError):
        return 'unknown'
    return 'unlimited' if soft == resource.RLIM_INFINITY else str(soft)


def apply(config: RealtimeConfig) -> list[str]:
    """Apply `config` to this process; returns what was done (NodeRuntimeError on refusal).

    Call it once the node (and with it every middleware thread) exists: threads created
    later inherit the policy, priority and affinity from the thread that creates them.
    """
    done: list[str] = []
    if config.cpus:
        cpus = set(config.cpus)
        try:
            for tid in _threads():
                os.sched_setaffinity(tid, cpus)
        except OSError as exc:
            msg = (
                f'rt.cpus {sorted(cpus)}: cannot pin the process ({exc.strerror}); this machine '
                f'has CPUs {sorted(os.sched_getaffinity(0))}'
            )
            raise NodeRuntimeError(msg) from exc
        done.append(f'cpus {",".join(map(str, sorted(cpus)))}')
    if config.policy != 'other':
        param = os.sched_param(config.priority)
        try:
            for tid in _threads():
                os.sched_setscheduler(tid, _POLICIES[config.policy], param)
        except PermissionError as exc:
            msg = (
                f'rt.policy {config.policy} priority {config.priority}: not permitted '
                f'(needs CAP_SYS_NICE or an rtprio limit >= {config.priority}; '
                f'`ulimit -r` is {_rtprio_limit()})'
            )
            raise NodeRuntimeError(msg) from exc
        except OSError as exc:
            msg = f'rt.policy {config.policy} priority {config.priority}: {exc.strerror}'
            raise NodeRuntimeError(msg) from exc
        done.append(f'{config.policy} {config.priority}')
    if config.lock_memory:
        _mlockall()
        done.append('memory locked')
    if config.gc != 'default':
        gc.collect()
        if config.gc == 'freeze':
            gc.freeze()
            gc.set_threshold(*FROZEN_THRESHOLDS)
        else:
            gc.disable()
        done.append(f'gc {config.gc}')
    return done


def _mlockall() -> None:
    libc = ctypes.CDLL(ctypes.util.find_library('c') or 'libc.so.6', use_errno=True)
    if libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) != 0:
        err = ctypes.get_errno()
        try:
            soft, _ = resource.getrlimit(resource.RLIMIT_MEMLOCK)
            limit = 'unlimited' if soft == resource.RLIM_INFINITY else f'{soft} bytes'
        except (OSError, ValueError):
            limit = 'unknown'
        msg = (
            f'rt.lock_memory: mlockall failed ({os.strerror(err)}; needs CAP_IPC_LOCK or a '
            f'memlock limit above the process size, `ulimit -l` is {limit})'
        )
        raise NodeRuntimeError(msg)


def current() -> dict[str, Any]:
    """The scheduling state of the calling thread (for diagnostics and tests)."""
    policy = os.sched_getscheduler(0)
    names = {v: k for k, v in _POLICIES.items()}
    return {
        'policy': names.get(policy, str(policy)),
        'priority': os.sched_getparam(0).sched_priority,
        'cpus': sorted(os.sched_getaffinity(0)),
        'gc_frozen': gc.get_freeze_count(),
        'gc_enabled': gc.isenabled(),
    }
