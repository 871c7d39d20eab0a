"""The start-up protocol's rules, on made-up graphs (the node tests run them for real)."""

from __future__ import annotations

from fsm_runtime.lossless import Gate, Settle, Stream


def test_settle_needs_an_unbroken_hold() -> None:
    s = Settle(hold_s=0.25)
    assert not s.update(True, now=0.0)
    assert not s.update(True, now=0.2)
    assert not s.update(False, now=0.21)  # broken: starts again
    assert not s.update(True, now=0.3)
    assert s.update(True, now=0.56)


def test_the_gate_waits_for_matches_latched_state_and_a_still_graph() -> None:
    gate = Gate(timeout_s=3.0, stable_s=0.5)
    cmd = Stream(name='/fsm/command', publishers=1, matched=0)
    mode = Stream(name='/fsm/controller/mode', publishers=1, matched=1, latched_unseen=True)
    assert not gate.check(0, [cmd], now=0.0).open  # no gate publisher yet
    assert not gate.check(1, [cmd, mode], now=0.1).open  # command not matched
    cmd = Stream(name='/fsm/command', publishers=1, matched=1)
    assert not gate.check(1, [cmd, mode], now=0.8).open  # the latched mode has not arrived
    mode = Stream(name='/fsm/controller/mode', publishers=1, matched=1)
    decision = gate.check(1, [cmd, mode], now=0.9)  # the graph has held still since 0.1 s
    assert decision.open
    assert decision.pending == ()


def test_the_gate_opens_at_its_timeout_and_names_what_is_pending() -> None:
    gate = Gate(timeout_s=3.0, stable_s=0.5)
    cmd = Stream(name='/fsm/command', publishers=1, matched=0)
    assert not gate.check(1, [cmd], now=10.0).open
    decision = gate.check(1, [cmd], now=13.0)
    assert decision.open
    assert decision.pending == ('/fsm/command',)
    # a new publisher restarts the stillness clock
    gate2 = Gate(timeout_s=30.0, stable_s=0.5)
    ok = Stream(name='/fsm/command', publishers=1, matched=1)
    assert not gate2.check(1, [ok], now=0.0).open
    more = Stream(name='/fsm/command', publishers=2, matched=2)
    assert not gate2.check(1, [more], now=0.6).open
    assert gate2.check(1, [more], now=1.1).open


def test_the_gate_waits_for_an_expected_publisher_the_graph_does_not_show_yet() -> None:
    # Under load the recorder's graph can miss the controller for seconds: a gate that only
    # counted what the graph shows would open, and the controller's writer might leave before
    # it ever matched the recorder (a bag without a command).
    gate = Gate(timeout_s=10.0, stable_s=0.5)
    unseen = Stream(name='/fsm/command', publishers=0, matched=0, expected=1)
    mode = Stream(
        name='/fsm/controller/mode', publishers=0, matched=0, latched_unseen=True, expected=1
    )
    assert not gate.check(1, [unseen, mode], now=0.0).open
    assert not gate.check(1, [unseen, mode], now=5.0).open  # still, but not matched
    seen = Stream(name='/fsm/command', publishers=1, matched=1, expected=1)
    mode = Stream(
        name='/fsm/controller/mode', publishers=1, matched=1, latched_unseen=True, expected=1
    )
    assert not gate.check(1, [seen, mode], now=5.1).open  # the mode writer does not know us yet
    mode = Stream(name='/fsm/controller/mode', publishers=1, matched=1, expected=1)
    assert not gate.check(1, [seen, mode], now=5.2).open  # the graph changed at 5.1 s
    assert gate.check(1, [seen, mode], now=5.7).open
    # never there: the gate opens at its timeout and names it
    late = Gate(timeout_s=10.0, stable_s=0.5)
    assert not late.check(1, [unseen], now=0.0).open
    decision = late.check(1, [unseen], now=10.0)
    assert decision.open
    assert decision.pending == ('/fsm/command',)
