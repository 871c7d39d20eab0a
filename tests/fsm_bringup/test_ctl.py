"""fsm-ctl's value parsing (what `ros2 param set` does with YAML, plus numbers YAML 1.1 misses)."""

from __future__ import annotations

import math
import os

import pytest

from fsm_bringup.ctl import _coerce


@pytest.mark.parametrize(
    ('text', 'current', 'expected'),
    [
        ('1e9', 1.0, 1e9),  # YAML 1.1 reads this as a string
        ('2', 1.0, 2.0),  # an int given for a double parameter
        ('-0.5', 1.0, -0.5),
        ('1e400', 1.0, math.inf),  # reaches the node, which rejects it with its reason
        ('true', False, True),
        ('arc', 'pid', 'arc'),
        ('5', 'pid', '5'),  # a string parameter keeps the text
        ('3', 1, 3),
        ('[1, 2]', [0.5], [1.0, 2.0]),
    ],
)
def test_values_take_the_type_of_the_parameter(text: str, current: object, expected: object):
    got = _coerce(text, current)
    assert got == expected
    assert type(got) is type(expected)


def test_nan_becomes_a_double_for_the_node_to_reject() -> None:
    assert math.isnan(_coerce('nan', 1.0))


def test_a_bool_parameter_takes_only_true_or_false() -> None:
    with pytest.raises(ValueError, match='true/false'):
        _coerce('1', True)


def test_an_unset_array_takes_numbers_as_doubles() -> None:
    assert _coerce('[44, 200.5]', []) == [44.0, 200.5]
    assert all(type(v) is float for v in _coerce('[44, 200.5]', []))
    assert _coerce("['a']", []) == ['a']


def test_an_unanswered_parameter_request_is_sent_again_and_a_transition_is_not(
    monkeypatch,
) -> None:
    """DDS can lose a service request or its response while the service's endpoints still
    match the client's: an idempotent request goes again; a lifecycle transition goes once."""
    import rclpy
    from rclpy.task import Future

    from fsm_bringup import ctl

    monkeypatch.setattr(ctl, 'RESEND_S', 0.2)
    sent: list[Future] = []

    def send() -> Future:
        future = Future()
        sent.append(future)
        if len(sent) == 3:  # the first two are lost
            future.set_result('answer')
        return future

    owned = not rclpy.ok()  # other tests of this process may keep the context up
    if owned:
        rclpy.init()
    node = rclpy.create_node(f'fsm_ctl_resend_{os.getpid()}')
    try:
        assert ctl._answer(node, send, '/fsm/x', 5.0, resend=True) == 'answer'
        assert len(sent) == 3
        sent.clear()
        with pytest.raises(SystemExit) as stop:
            ctl._answer(node, send, '/fsm/x', 0.6, resend=False)
        assert stop.value.code == ctl.EXIT_UNREACHABLE
        assert len(sent) == 1
    finally:
        node.destroy_node()
        if owned:
            rclpy.try_shutdown()
