"""The managed (lifecycle) controller through the real lifecycle_msgs services of a process."""

from __future__ import annotations

import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest
from geometry_msgs.msg import Vector3Stamped
from lifecycle_msgs.msg import TransitionEvent
from lifecycle_msgs.srv import ChangeState, GetState

from fsm_msgs_py.convert import array_to_vector3, time_to_ns, vector3_to_array
from fsm_runtime import qos_profiles

pytestmark = [pytest.mark.ros, pytest.mark.slow]
BIN = Path(sys.executable).parent
DT_NS = 200_000
Y = (50e-6, -30e-6)  # a mirror at rest off zero: a fresh PID would answer with kp * e at once
PID_I = 1000.0
PID_P = 100.0


def _node(exe: str, params: Path) -> list[str]:
    return [str(BIN / exe), '--ros-args', '-r', '__ns:=/fsm', '--params-file', str(params)]


class Managed:
    """Clients of one node's lifecycle services, called from the test's listener node."""

    def __init__(self, listener: Any, target: str) -> None:
        self.listener = listener
        self.get = listener.node.create_client(GetState, f'{target}/get_state')
        self.change = listener.node.create_client(ChangeState, f'{target}/change_state')
        listener.wait_for(
            lambda: self.get.service_is_ready() and self.change.service_is_ready(),
            60,
            'the lifecycle services',
        )

    def _call(self, client: Any, request: Any) -> Any:
        done = threading.Event()
        future = client.call_async(request)
        future.add_done_callback(lambda _f: done.set())
        assert done.wait(30), 'no answer from the lifecycle service'
        return future.result()

    def state(self) -> str:
        return str(self._call(self.get, GetState.Request()).current_state.label)

    def transition(self, transition_id: int) -> bool:
        request = ChangeState.Request()
        request.transition.id = transition_id
        return bool(self._call(self.change, request).success)


class Feeder:
    """Publishes `measured` at ~500 Hz with consecutive stamps, as a real-time plant does."""

    def __init__(self, listener: Any) -> None:
        self.pub = listener.node.create_publisher(
            Vector3Stamped, '/fsm/measured', qos_profiles.STREAM_PUB
        )
        self.k = 0
        self.lock = threading.Lock()

    def send(self, n: int) -> tuple[int, int]:
        """n samples; (first, last) stamp sent."""
        with self.lock:
            first = self.k * DT_NS
            for _ in range(n):
                self.pub.publish(array_to_vector3(Y, stamp_ns=self.k * DT_NS))
                self.k += 1
                time.sleep(0.002)
            return first, (self.k - 1) * DT_NS


def test_each_transition_through_the_services_inactive_is_silent_activation_is_bumpless(
    procs, listener, params_file
) -> None:
    listener.subscribe('/fsm/command', Vector3Stamped, qos_profiles.STREAM_SUB_RECORDER)
    listener.subscribe('/fsm/controller/transition_event', TransitionEvent, qos_profiles.EVENTS)
    params = params_file(
        {
            'controller': {
                'autostart': 'unconfigured',
                'mode': 'pid',
                'pid.p': PID_P,
                'pid.i': PID_I,
                'pid.d': 0.0,
                'rate_hz': 5000.0,
                'watchdog_timeout': 30.0,
            }
        }
    )
    ctl = procs.start(_node('fsm-controller', params), name='controller')
    node = Managed(listener, '/fsm/controller')
    feed = Feeder(listener)
    assert node.state() == 'unconfigured'
    feed.send(20)  # unconfigured: not even subscribed
    # configure: validated, built, inactive; it subscribes but commands nothing
    assert node.transition(1)
    assert node.state() == 'inactive'
    listener.wait_for(lambda: feed.pub.get_subscription_count() > 0, 30, 'the subscription')
    feed.send(50)
    time.sleep(0.5)
    assert listener.get('/fsm/command') == []
    # activate: the first command answers the first measurement after it, bumplessly
    assert node.transition(3)
    assert node.state() == 'active'
    first, _ = feed.send(50)
    listener.wait_for(lambda: len(listener.get('/fsm/command')) >= 50, 30, 'the commands')
    cmds = listener.get('/fsm/command')
    assert time_to_ns(cmds[0].header.stamp) == first  # commanding from a known sample
    u0 = vector3_to_array(cmds[0])[1]
    dt = DT_NS * 1e-9
    # From 0 V on: one step of the integrator, i * dt * e (e = -y), not the jump a fresh law
    # makes (its first command is (p + i dt) e: 100x larger here).
    for axis in (0, 1):
        assert u0[axis] == pytest.approx(-PID_I * dt * Y[axis], rel=1e-9)
        assert abs(u0[axis]) < 0.02 * abs((PID_P + PID_I * dt) * Y[axis])
    # deactivate (zero): one 0 V command, then silence
    assert node.transition(4)
    assert node.state() == 'inactive'
    listener.wait_for(
        lambda: vector3_to_array(listener.get('/fsm/command')[-1])[1].tolist() == [0.0, 0.0],
        10,
        'the 0 V command of deactivate',
    )
    n = len(listener.get('/fsm/command'))
    feed.send(50)
    time.sleep(0.5)
    assert len(listener.get('/fsm/command')) == n
    # cleanup: unconfigured, its topics gone
    assert node.transition(2)
    assert node.state() == 'unconfigured'
    # a transition the state does not have is refused; the node lives on
    assert not node.transition(3)
    assert node.state() == 'unconfigured'
    assert ctl.poll() is None
    listener.wait_for(lambda: feed.pub.get_subscription_count() == 0, 30, 'the subscription to go')
    goals = [e.goal_state.label for e in listener.get('/fsm/controller/transition_event')]
    assert [g for g in goals if g in ('inactive', 'active', 'unconfigured')] == [
        'inactive',
        'active',
        'inactive',
        'unconfigured',
    ]
    assert procs.stop(ctl) == 0


def test_a_configure_that_fails_says_why_and_stays_unconfigured(
    procs, listener, params_file
) -> None:
    # the core accepts it, the node cannot run it (no velocity topic in the contract)
    bad = {'velocity.source': 'measured'}
    params = params_file({'controller': {'autostart': 'unconfigured', **bad}})
    ctl = procs.start(_node('fsm-controller', params), name='controller')
    node = Managed(listener, '/fsm/controller')
    lc = subprocess.run(
        [str(BIN / 'fsm-ctl'), 'lifecycle', 'controller', 'configure'],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert lc.returncode == 1, lc.stdout + lc.stderr
    assert 'refused configure (from unconfigured, now unconfigured' in lc.stderr
    assert node.state() == 'unconfigured'
    listener.wait_for(
        lambda: 'configure failed, staying unconfigured: velocity.source' in procs.output(ctl),
        10,
        'the reason in the log',
    )
    assert ctl.poll() is None  # managed: a refused configure is not the end of the node
    assert procs.stop(ctl) == 0
    # self-started (the default): the same refusal ends the node with the reason, exit 2
    started = subprocess.run(
        _node('fsm-controller', params_file({'controller': bad}, name='self.yaml')),
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert started.returncode == 2
    assert 'invalid controller parameters: velocity.source' in started.stderr


def test_an_error_in_a_transition_goes_through_error_processing_with_0_v(listener) -> None:
    """In-process, through rclpy's real state machine: a transition callback that raises (an
    injected fault, as an amplifier driver failing on enable would) sends 0 V, logs the reason
    and leaves the node unconfigured, ready to be configured again."""
    from lifecycle_msgs.msg import State
    from rclpy.lifecycle import TransitionCallbackReturn
    from rclpy.parameter import Parameter

    from fsm_control.node import ControllerNode

    listener.subscribe('/fsm/command', Vector3Stamped, qos_profiles.STREAM_SUB_RECORDER)
    node = ControllerNode(parameter_overrides=[Parameter('autostart', value='unconfigured')])
    try:
        assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS
        listener.wait_for(
            lambda: listener.node.count_publishers('/fsm/command') > 0, 30, 'the command topic'
        )

        def broken(state: Any) -> TransitionCallbackReturn:
            msg = 'amplifier refused to enable'
            raise RuntimeError(msg)

        node._callbacks[State.TRANSITION_STATE_ACTIVATING] = broken  # the injected fault
        assert node.trigger_activate() == TransitionCallbackReturn.ERROR
        assert node._state_machine.current_state[1] == 'unconfigured'
        assert not node.active
        listener.wait_for(lambda: bool(listener.get('/fsm/command')), 30, 'the 0 V command')
        assert vector3_to_array(listener.get('/fsm/command')[-1])[1].tolist() == [0.0, 0.0]
        level, message, values = node._diagnostics()
        assert level == 2  # ERROR, with the reason
        assert 'RuntimeError: amplifier refused to enable' in message
        assert values['lifecycle'] == 'unconfigured'
        # and it can be configured again
        assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS
        assert node._state_machine.current_state[1] == 'inactive'
    finally:
        node.destroy_node()
