"""The node's deferred uncertainty check (``SimNode._idle``): in parts between inputs
(a source's two solves each, then the verdict), stopped by a torque input that waits."""

from __future__ import annotations

from typing import Any

import pytest
from phrii_sim_node.core import uncertainty as un
from phrii_sim_node.core.outputs import estimate
from rclpy.serialization import deserialize_message

from phrii_msgs.msg import RelativeDisplacement

from .test_templates import joint_state


def test_the_check_runs_between_inputs_and_gives_the_whole_verdict(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The node in this process with the shipped uncertainty (priors), its displacement
    publisher read where it is called. A refresh's estimate says ``check_pending``; a torque
    input that is waiting when a part ends (the subscription's take, made to hand over a
    serialised input at that moment) is solved before the next part and still says
    ``check_pending``; the parts left run once nothing waits, and the next estimate at that
    load names what the check run whole names there."""
    import rclpy
    from phrii_sim_node.live.sim_node import SimNode

    rclpy.init(args=[])
    node = None
    try:
        node = SimNode()
        prop = node.propagator
        assert prop is not None and len(prop.sources.sources) >= 2
        sent: list[bytes] = []
        node.pub_disp.publish = sent.append  # type: ignore[method-assign]

        def last() -> RelativeDisplacement:
            out = deserialize_message(sent[-1], RelativeDisplacement)
            assert out.valid, out.reason
            return out

        parts: list[bool] = []
        step = prop.check_step

        def counted() -> bool:
            parts.append(prop.check_pending)
            return step()

        monkeypatch.setattr(prop, 'check_step', counted)
        node._solve_and_publish(joint_state(node, -0.5))  # the first input refreshes
        assert last().untrusted_because[0] == 'check_pending' and prop.check_pending
        eq = node.live.est.last
        assert eq is not None
        whole = un.Propagator(node.model, prop.sources).update(eq, estimate(node.model, eq))
        assert whole.departures  # the shipped priors at -0.5 N m: a skewed one
        # a torque input comes while the first part runs: _idle hands it over before the next
        arriving = [joint_state(node, -0.5)]
        take = node._take_one

        def take_one(sub: Any, raw: bool = False) -> Any:
            if sub is node._torque_sub and parts and arriving:
                return arriving.pop()
            return take(sub, raw)

        monkeypatch.setattr(node, '_take_one', take_one)
        waiting = node._idle()
        assert waiting is not None and len(parts) == 1 and prop.check_pending
        monkeypatch.setattr(node, '_take_one', take)
        node._on_torque(waiting)  # nothing waits after it: the parts left run
        assert last().untrusted_because[0] == 'check_pending'
        assert len(parts) == len(prop.sources.sources) + 1 and not prop.check_pending
        node._on_torque(joint_state(node, -0.5))
        done = last()
        assert list(done.untrusted_because) == list(whole.untrusted_because)
        assert not done.uncertainty_trusted
        assert len(parts) == len(prop.sources.sources) + 1  # no refresh, no new check
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


def test_under_lockstep_the_check_runs_whole_before_the_next_input(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """With ``ack_inputs`` (a lockstep replay) a waiting input does not stop the check:
    which estimates say ``check_pending`` is then the same on every machine."""
    import rclpy
    from phrii_sim_node.live.sim_node import SimNode

    rclpy.init(args=['--ros-args', '-p', 'ack_inputs:=true'])
    node = None
    try:
        node = SimNode()
        prop = node.propagator
        assert prop is not None
        node.pub_disp.publish = lambda _data: None  # type: ignore[method-assign]
        node._solve_and_publish(joint_state(node, -0.5))
        assert prop.check_pending
        waiting = joint_state(node, -0.5)
        take = node._take_one
        monkeypatch.setattr(
            node,
            '_take_one',
            lambda sub, raw=False: waiting if sub is node._torque_sub else take(sub, raw),
        )
        assert node._idle() is None and not prop.check_pending
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
