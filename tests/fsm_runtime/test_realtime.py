"""The real-time set-up: what it refuses, and what it does to a process (in a child)."""

from __future__ import annotations

import gc
import json
import os
import subprocess
import sys
import textwrap

import pytest

from fsm_runtime.errors import NodeRuntimeError
from fsm_runtime.realtime import (
    FROZEN_THRESHOLDS,
    SPECS,
    RealtimeConfig,
    apply,
    config_from_params,
)


def test_the_default_asks_for_nothing_and_the_specs_match_it() -> None:
    assert not RealtimeConfig().requested
    assert config_from_params({s.name: s.default for s in SPECS}) == RealtimeConfig()
    assert apply(RealtimeConfig()) == []


@pytest.mark.parametrize(
    ('values', 'reason'),
    [
        ({'rt.policy': 'fifo', 'rt.priority': 0}, 'rt.priority must be 1-99 with rt.policy fifo'),
        ({'rt.policy': 'other', 'rt.priority': 5}, 'rt.priority 5 needs rt.policy fifo or rr'),
        ({'rt.policy': 'deadline'}, 'rt.policy must be one of other, fifo, rr'),
        ({'rt.cpus': [-1]}, 'rt.cpus must be CPU numbers >= 0'),
        ({'rt.gc': 'sometimes'}, 'rt.gc must be default, freeze or off'),
    ],
)
def test_bad_requests_are_refused_with_the_reason(values: dict, reason: str) -> None:
    with pytest.raises(NodeRuntimeError, match=reason):
        config_from_params(values)


CHILD = textwrap.dedent(
    """
    import gc, json, os, sys, threading, time
    from fsm_runtime.realtime import RealtimeConfig, apply, current
    ready = threading.Event()
    def worker():  # stands for a middleware thread created before the set-up
        ready.set()
        time.sleep(2)
    t = threading.Thread(target=worker); t.start(); ready.wait()
    cfg = RealtimeConfig(**json.loads(sys.argv[1]))
    done = apply(cfg)
    tids = os.listdir('/proc/self/task')
    print(json.dumps({
        'done': done,
        'state': current(),
        'threads': {tid: os.sched_getscheduler(int(tid)) for tid in tids},
        'thresholds': gc.get_threshold(),
        'locked_kb': int([l for l in open('/proc/self/status') if l.startswith('VmLck')][0].split()[1]),
    }))
    """
)


def _child(**cfg: object) -> dict:
    out = subprocess.run(
        [sys.executable, '-c', CHILD, json.dumps(cfg)],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.skipif(os.geteuid() != 0, reason='needs CAP_SYS_NICE and CAP_IPC_LOCK (root)')
def test_fifo_locked_memory_frozen_gc_and_affinity_on_every_thread() -> None:
    got = _child(policy='fifo', priority=42, cpus=[0], lock_memory=True, gc='freeze')
    assert got['done'] == ['cpus 0', 'fifo 42', 'memory locked', 'gc freeze']
    assert got['state']['policy'] == 'fifo'
    assert got['state']['priority'] == 42
    assert got['state']['cpus'] == [0]
    assert got['state']['gc_frozen'] > 0
    assert len(got['threads']) >= 2
    assert set(got['threads'].values()) == {os.SCHED_FIFO}
    assert tuple(got['thresholds']) == FROZEN_THRESHOLDS
    assert got['locked_kb'] > 1000


def test_gc_off_disables_the_collector_in_the_process() -> None:
    got = _child(gc='off')
    assert got['done'] == ['gc off']
    assert got['state']['gc_enabled'] is False
    assert gc.isenabled()  # not ours
