"""`fsm-launch` tells the truth: exit codes from the bag, the stop protocol, start timeout, --rt."""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from waiting import wait_for

from fsm_bag import open_bag, read_vector3
from fsm_bringup import launch
from fsm_runtime import markers

pytestmark = [pytest.mark.ros, pytest.mark.slow]
BIN = Path(sys.executable).parent
DT_NS = 200_000
PID = re.compile(r'^\s+(\w+)\s+pid (\d+)', re.M)


def _fsm_bag(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [str(BIN / 'fsm-bag'), *args], capture_output=True, text=True, timeout=120, check=False
    )


def _running(logs: Path) -> bool:
    plant = logs / 'plant_sim.log'
    return plant.exists() and markers.RUN_STARTED in plant.read_text(errors='replace')


def _pids(procs, proc) -> dict[str, int]:
    return {name: int(pid) for name, pid in PID.findall(procs.output(proc))}


def test_a_killed_recorder_fails_the_launch_and_the_bag_says_it_was_cut(procs, tmp_path) -> None:
    bag, logs = tmp_path / 'bag', tmp_path / 'logs'
    run = procs.start(
        [str(BIN / 'fsm-launch'), '--record', str(bag), '--log-dir', str(logs)], name='launch'
    )
    wait_for(lambda: _running(logs), 60, 'the run to start')
    time.sleep(2.5)  # a flush or two of the recorder (flush_interval_s 1)
    pids = _pids(procs, run)
    os.kill(pids['analysis'], signal.SIGKILL)
    assert run.wait(timeout=90) == 1, procs.output(run)
    out = procs.output(run)
    assert 'analysis exited with code -9' in out, out
    assert 'is truncated' in out, out
    info = _fsm_bag('info', str(bag))
    assert info.returncode == 1
    assert 'is truncated' in info.stderr, info.stderr
    assert 'fsm-bag recover' in info.stderr, info.stderr
    assert _fsm_bag('recover', str(bag)).returncode == 0
    again = _fsm_bag('info', str(bag))
    assert again.returncode == 0, again.stderr
    assert re.search(r'Status:\s+recovered: 1 of 1 files rebuilt', again.stdout), again.stdout
    with open_bag(bag) as b:
        stamps = read_vector3(b, '/fsm/measured').stamp_ns
    # What was flushed before the kill is there: every sample from 0 up to the cut (how many
    # depends on the machine's load: 814 once beside a busy process, ~2 400 when idle).
    kept = np.unique(stamps)  # (a re-sent sample is recorded with its own stamp again)
    assert kept.size > 100
    assert np.array_equal(kept, np.arange(kept.size) * 200_000)


def test_a_recorder_that_falls_behind_slows_the_loop_and_loses_nothing(procs, tmp_path) -> None:
    """The recorder is stopped (SIGSTOP) until the loop waits for it (pacing) instead of
    letting its writers' history wrap, without tripping the controller's watchdog; stopped right
    after it resumes, the launcher lets it take its backlog, and the bag is complete from
    sample 0 to the end."""
    bag, logs = tmp_path / 'bag', tmp_path / 'logs'
    run = procs.start(
        [str(BIN / 'fsm-launch'), '--record', str(bag), '--log-dir', str(logs)], name='launch'
    )
    wait_for(lambda: _running(logs), 60, 'the run to start')
    recorder = _pids(procs, run)['analysis']
    os.kill(recorder, signal.SIGSTOP)

    def paced() -> bool:
        # the plant or the controller, whichever reaches its pace point first (PACE_EVERY),
        # logs the wait once it has lasted PACE_WARN_S: however fast this machine runs
        return any(
            'waiting for a slow reader' in (logs / f'{n}.log').read_text(errors='replace')
            for n in ('plant_sim', 'controller')
        )

    wait_for(paced, 60, 'the loop to wait for the stopped recorder')
    os.kill(recorder, signal.SIGCONT)
    run.send_signal(signal.SIGINT)
    assert run.wait(timeout=90) == 0, procs.output(run)
    out = procs.output(run)
    assert 'killed' not in out, out
    # The paused plant re-sent its sample while it waited: the controller saw a live plant,
    # not a dead one (a trip would reset the law in the middle of a deterministic run).
    controller = (logs / 'controller.log').read_text()
    assert 'no valid measurement' not in controller, controller[-2000:]
    with open_bag(bag) as b:
        stamps = np.unique(read_vector3(b, '/fsm/measured').stamp_ns)
        commands = set(read_vector3(b, '/fsm/command').stamp_ns.tolist())
    last = int(stamps.max())
    assert stamps.tolist() == list(range(0, last + DT_NS, DT_NS))
    assert set(range(0, last, DT_NS)) <= commands


def test_a_graph_that_does_not_start_in_time_is_stopped_with_exit_2(procs, tmp_path) -> None:
    params = tmp_path / 'p.yaml'  # the plant waits for readers that never come
    params.write_text('/fsm/plant_sim:\n  ros__parameters:\n    wait_for_subscribers: 5\n')
    run = subprocess.run(
        [
            str(BIN / 'fsm-launch'),
            '--params',
            str(params),
            '--log-dir',
            str(tmp_path / 'logs'),
            '--start-timeout',
            '12',  # the nodes are ready long before (<= 3 s beside a busy process)
            '--quiet',
        ],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert run.returncode == 2, run.stdout + run.stderr
    assert 'the graph did not start within 12 s' in run.stderr
    assert 'every node is ready, but the plant did not start' in run.stderr


def test_nodes_that_never_become_ready_are_named(tmp_path, monkeypatch, capsys) -> None:
    stuck = tmp_path / 'stuck-node'
    stuck.write_text('#!/bin/sh\nexec sleep 120\n')  # never logs its ready line
    stuck.chmod(0o755)
    monkeypatch.setitem(launch.EXECUTABLES, 'vibration', str(stuck))
    t0 = time.monotonic()
    code = launch.main(
        ['--log-dir', str(tmp_path / 'logs'), '--start-timeout', '8', '--stop-timeout', '3']
    )
    assert code == 2
    err = capsys.readouterr().err
    assert 'did not start within 8 s: never ready: vibration' in err, err
    assert 'vibration (-9, killed)' in err, err  # it ignored SIGINT: killed at the stop timeout
    assert time.monotonic() - t0 < 30


@pytest.mark.parametrize('flag', ['--duration', '--start-timeout', '--stop-timeout'])
@pytest.mark.parametrize('value', ['-1', 'inf', 'nan', 'soon'])
def test_a_bad_number_of_seconds_is_one_line_and_exit_2(flag, value, capsys) -> None:
    assert launch.main([flag, value]) == 2  # before anything starts
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert flag in err
    assert ('expected a number' if value == 'soon' else 'must be a finite number >= 0') in err


#: The real-time benchmark's timing set-up (bench/graph.py): the paper's 5-kHz gains do not
#: hold the mirror at 1 kHz, a slow integral loop does; no vibration (beyond 500 Hz).
REALTIME_1KHZ = """
/fsm/plant_sim:
  ros__parameters: {rate_hz: 1000.0, duration_s: 3.0}
/fsm/controller:
  ros__parameters:
    rate_hz: 1000.0
    velocity.cutoff_hz: 200.0
    pid.d_cutoff_hz: 200.0
    feedback.alpha: 0.0
    pid.p: 0.0
    pid.i: 500.0
    pid.d: 0.0
"""


@pytest.mark.slow
def test_a_real_time_run_free_runs_on_the_wall_clock_and_is_answered(procs, tmp_path) -> None:
    """--time-mode realtime end to end, recorded: the plant ticks at 1 kHz of wall time
    whoever answers, the controller answers every tick it made, and the launcher does not
    take the cycles the plant missed (gaps in every stamp stream) for samples lost."""
    params, bag, logs = tmp_path / 'rt.yaml', tmp_path / 'bag', tmp_path / 'logs'
    params.write_text(REALTIME_1KHZ)
    argv = [str(BIN / 'fsm-launch'), '--time-mode', 'realtime', '--no-vibration']
    run = procs.start(
        [*argv, '--params', str(params), '--record', str(bag), '--log-dir', str(logs)],
        name='launch',
    )
    t0 = time.time_ns()
    assert run.wait(timeout=120) == 0, procs.output(run)
    t1 = time.time_ns()
    with open_bag(bag) as b:
        stamps = np.unique(read_vector3(b, '/fsm/measured').stamp_ns)
        commands = np.unique(read_vector3(b, '/fsm/command').stamp_ns)
    assert t0 < stamps[0] < stamps[-1] < t1  # stamped by the wall clock, not simulated time
    assert np.setdiff1d(stamps[:-1], commands).size == 0  # every tick made is answered
    plant = (logs / 'plant_sim.log').read_text()
    missed = launch.missed_cycles(plant)
    assert re.search(rf'plant stopped at sample 3000 \(3\.000 s, {missed} cycles missed\)', plant)
    assert launch.samples_made(plant) == 3000  # its 3 s at 1 kHz: ticks made, none past them
    assert stamps.size == 3000  # every one in the bag (exit 0: the bag is complete)
    # The plant ticks on a 1-kHz wall-clock grid: the periods the bag's stamps span are the
    # ticks it made plus the cycles it says it missed (a busy computer misses some; the
    # stamp and the tick read two clocks, and the last tick's jitter rounds: 1 either way).
    periods = round((stamps[-1] - stamps[0]) / 1e6) + 1
    assert abs(periods - (stamps.size + missed)) <= 2, (periods, stamps.size, missed)
    out = procs.output(run)
    if missed:
        assert f'the real-time plant missed {missed} cycles' in out, out


def _sched(pid: int) -> tuple[int, int]:
    return os.sched_getscheduler(pid), os.sched_getparam(pid).sched_priority


def _locked_kib(pid: int) -> int:
    status = Path(f'/proc/{pid}/status').read_text()
    match = re.search(r'VmLck:\s+(\d+) kB', status)
    return int(match.group(1)) if match else 0


def test_rt_runs_the_loop_under_sched_fifo_with_locked_memory(procs, tmp_path) -> None:
    logs = tmp_path / 'logs'
    run = procs.start(
        [str(BIN / 'fsm-launch'), '--rt', '--log-dir', str(logs), '--duration', '30'],
        name='launch',
    )
    wait_for(lambda: _running(logs), 60, 'the run to start')
    pids = _pids(procs, run)
    want = {'plant_sim': 80, 'controller': 80, 'vibration': 70}
    for name, priority in want.items():
        assert _sched(pids[name]) == (os.SCHED_FIFO, priority), name
        assert _locked_kib(pids[name]) > 10_000, name  # the whole process, not a page
        # every thread, the middleware's too
        for tid in os.listdir(f'/proc/{pids[name]}/task'):
            assert os.sched_getscheduler(int(tid)) == os.SCHED_FIFO, (name, tid)
        # the node logs what it applied once apply() returns, and the log file is written
        # through the launcher: the line may trail the scheduling change seen above
        line = f'real time: fifo {priority}, memory locked, gc freeze'
        log = logs / f'{name}.log'
        wait_for(lambda log=log, line=line: line in log.read_text(), 20, f'{name}: {line}')
    run.send_signal(signal.SIGINT)
    assert run.wait(timeout=60) == 0, procs.output(run)


def test_a_refused_rt_request_is_one_line_and_exit_2() -> None:
    """Without the privilege (no CAP_SYS_NICE, rtprio limit 0) the node says why, and stops."""
    setpriv = shutil.which('setpriv')  # util-linux, an essential package on Debian
    assert setpriv is not None

    def no_rtprio() -> None:
        import resource

        resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0))

    run = subprocess.run(
        [
            setpriv,
            '--bounding-set=-sys_nice',
            str(BIN / 'fsm-controller'),
            '--ros-args',
            '-r',
            '__ns:=/fsm',
            '-p',
            'rt.policy:=fifo',
            '-p',
            'rt.priority:=50',
        ],
        capture_output=True,
        text=True,
        timeout=60,
        preexec_fn=no_rtprio,
        check=False,
    )
    assert run.returncode == 2, run.stdout + run.stderr
    lines = [ln for ln in run.stderr.splitlines() if 'rt.policy' in ln]
    assert len(lines) == 1, run.stderr
    assert 'rt.policy fifo priority 50: not permitted' in lines[0]
    assert '`ulimit -r` is 0' in lines[0]


def test_no_activate_leaves_the_controller_inactive_until_a_manager_activates_it(
    procs, tmp_path
) -> None:
    logs = tmp_path / 'logs'
    params = tmp_path / 'p.yaml'  # 1 s of simulated time: the plant ends the run itself
    params.write_text('/fsm/plant_sim:\n  ros__parameters:\n    duration_s: 1.0\n')
    run = procs.start(
        [
            *(str(BIN / 'fsm-launch'), '--no-activate', '--params', str(params)),
            *('--log-dir', str(logs)),
        ],
        name='launch',
    )
    wait_for(lambda: _running(logs), 60, 'the run to start')

    def ctl(action: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [str(BIN / 'fsm-ctl'), 'lifecycle', 'controller', action],
            capture_output=True,
            text=True,
            timeout=60,
            check=False,
        )

    assert ctl('state').stdout.strip() == 'inactive'
    time.sleep(1.0)
    # an inactive controller commands nothing: the lock-step plant waits at sample 0
    assert run.poll() is None
    assert 'simulated' not in (logs / 'plant_sim.log').read_text()
    act = ctl('activate')
    assert act.returncode == 0, act.stderr
    assert act.stdout.strip() == '/fsm/controller: inactive -> active'
    assert run.wait(timeout=120) == 0, procs.output(run)
    assert 'simulated 5000 samples (1 s): done' in (logs / 'plant_sim.log').read_text()
