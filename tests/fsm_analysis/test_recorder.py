"""The recorder core (no ROS): lazy topics with offered QoS, counters, health, QoS adaptation."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fsm_analysis.errors import AnalysisError
from fsm_analysis.recorder import (
    ERROR,
    OK,
    WARN,
    GapCounter,
    Recorder,
    RecorderSettings,
    compatible,
    is_stamped,
    subscription_policy,
)
from fsm_bag import BagError, open_bag
from fsm_bag.stored_qos import Durability, QosProfile, Reliability
from fsm_msgs_py.cdr import encode_vector3_stamped, header_stamps

RELIABLE = QosProfile(reliability=Reliability.RELIABLE)
BEST_EFFORT = QosProfile(reliability=Reliability.BEST_EFFORT)
LATCHED = QosProfile(depth=1, durability=Durability.TRANSIENT_LOCAL)


def test_subscription_policy_matches_every_publisher() -> None:
    assert subscription_policy([]) == (Reliability.RELIABLE, Durability.VOLATILE)
    assert subscription_policy([RELIABLE, RELIABLE]) == (Reliability.RELIABLE, Durability.VOLATILE)
    assert subscription_policy([RELIABLE, BEST_EFFORT])[0] == Reliability.BEST_EFFORT
    assert subscription_policy([LATCHED])[1] == Durability.TRANSIENT_LOCAL
    assert subscription_policy([LATCHED, RELIABLE])[1] == Durability.VOLATILE
    request = (Reliability.RELIABLE, Durability.TRANSIENT_LOCAL)
    assert compatible(request, [LATCHED]) == []
    assert compatible(request, [BEST_EFFORT, RELIABLE]) == [BEST_EFFORT, RELIABLE]


def test_settings_validate_and_map_to_writer_options() -> None:
    opts = RecorderSettings(output='x', max_file_size=0, max_file_duration_s=60.0).writer_options()
    assert opts.max_file_size is None
    assert opts.max_file_duration_s == 60.0
    assert RecorderSettings(flush_interval_s=0.0).writer_options().flush_interval_s is None
    assert not RecorderSettings().enabled
    with pytest.raises(AnalysisError):
        RecorderSettings(compression='gzip')
    with pytest.raises(AnalysisError):
        RecorderSettings(flush_interval_s=-1.0)
    with pytest.raises(AnalysisError):
        Recorder(RecorderSettings())


def test_recorder_writes_counts_and_reports(tmp_path: Path) -> None:
    rec = Recorder(RecorderSettings(output=str(tmp_path / 'bag'), fsync=False))
    data = encode_vector3_stamped([0, 200_000, 400_000], [[1e-6, 0], [2e-6, 0], [3e-6, 0]])
    rec.add_topic('/fsm/measured', 'geometry_msgs/msg/Vector3Stamped', [RELIABLE])
    for i, d in enumerate(data):
        assert rec.write('/fsm/measured', 1000 + i, d)
    rec.lost('/fsm/measured', 2)
    level, message, values = rec.health()
    assert level == WARN
    assert 'dropped' in message
    assert values['messages'] == 3
    assert values['/fsm/measured dropped'] == 2
    with pytest.raises(BagError, match='unknown to the Jazzy typestore'):
        rec.add_topic('/fsm/custom', 'no_such_pkg/msg/Nothing', [])
    rec.close()
    assert rec.durable_count == 3
    assert 'measured: 3, 2 missing' in rec.summary()
    with open_bag(tmp_path / 'bag') as bag:
        info = bag.topics['/fsm/measured']
        assert info.count == 3
        assert info.qos == (RELIABLE,)
    # a closed (or failed) bag refuses further messages without raising
    assert not rec.write('/fsm/measured', 2000, data[0])
    level, message, _ = rec.health()
    assert level == ERROR
    assert 'failed' in message


def test_health_ok(tmp_path: Path) -> None:
    rec = Recorder(RecorderSettings(output=str(tmp_path / 'b'), fsync=False))
    level, _, values = rec.health()
    assert level == OK
    assert values['flush_age_s'] == 0.0
    rec.close()


def test_gap_counter_infers_missing_samples_from_stamps() -> None:
    period = 200_000
    stamps = np.arange(100, dtype=np.int64) * period
    counter = GapCounter()
    assert counter.add(stamps[:50]) == 0
    assert counter.add(np.delete(stamps[50:], [10, 11, 30])) == 3  # across the batch boundary
    counter = GapCounter()
    jitter = stamps.copy()
    jitter[20] += int(0.6 * period)  # late, then the next one on time: no loss
    assert counter.add(jitter) == 0
    counter = GapCounter()
    repeats = np.repeat(stamps, 2)  # lock-step re-sends
    assert counter.add(repeats) == 0
    counter = GapCounter()
    wall = np.append(stamps, 1_797_000_000_000_000_000)  # the watchdog's 0 V, system time
    assert counter.add(wall) == 0
    assert counter.add(stamps[-5:] + period * 5) == 0  # the stream goes on from where it was
    restart = GapCounter()
    restart.add(stamps)
    assert restart.add(stamps[:20]) == 0  # a restarted source counts from 0 again


def test_header_stamps_and_stamped_types() -> None:
    data = encode_vector3_stamped([5, 1_500_000_000], [[0, 0], [0, 0]])
    assert header_stamps(data).tolist() == [5, 1_500_000_000]
    assert header_stamps([]).size == 0
    assert is_stamped('geometry_msgs/msg/Vector3Stamped')
    assert is_stamped('sensor_msgs/msg/JointState')
    assert not is_stamped('std_msgs/msg/String')
    assert not is_stamped('rosgraph_msgs/msg/Clock')
    assert not is_stamped('no_such/msg/Type')


def test_missing_at_the_ends_of_a_stream_is_judged_against_measured() -> None:
    from fsm_analysis.recorder import GapCounter, missing_at_ends

    dt = 200_000
    meas, cmd = GapCounter(), GapCounter()
    meas.add(np.arange(0, 10_001) * dt)  # samples 0..10000 (the final state included)
    cmd.add(np.arange(255, 9_990) * dt)  # the first 255 and the last 10 commands lost
    assert cmd.missing == 0  # between its own stamps nothing is missing
    assert missing_at_ends(cmd, meas) == (255, 10)
    whole = GapCounter()
    whole.add(np.arange(0, 10_000) * dt)  # every command: the final state has none
    assert missing_at_ends(whole, meas) == (0, 0)
    sparse = GapCounter()
    sparse.add(np.arange(100, 5_000, 10) * dt)  # another period (state_every 10): not judged
    assert missing_at_ends(sparse, meas) == (0, 0)
    assert missing_at_ends(GapCounter(), meas) == (0, 0)
