"""Peer: when a lockstep plant takes a node for gone."""

from hopper_sim.peers import Peer


def _peer() -> Peer:
    return Peer("controller", "/hopper/torque_command", "/hopper/hop_summary")


def test_a_peer_never_seen_is_not_gone():
    # a plant driven by a user's own controller: no estimator in the graph, ever
    p = _peer()
    assert not any(p.gone(0) for _ in range(100))


def test_a_peer_that_left_the_graph_is_gone():
    p = _peer()
    assert not p.gone(1)
    assert p.gone(0)


def test_an_expired_lease_is_gone_while_the_graph_still_lists_the_writer():
    p = _peer()
    p.liveliness(1)
    assert not p.gone(1)
    p.liveliness(0)  # killed: its lease expired, its writer still in the graph
    assert p.gone(1)


def test_a_live_peer_is_waited_for_however_long():
    p = _peer()
    p.liveliness(1)
    assert not any(p.gone(1) for _ in range(10_000))


def test_a_restarted_peer_is_back():
    p = _peer()
    p.liveliness(1)
    p.liveliness(0)
    assert p.gone(1)
    p.liveliness(1)  # the new process's writer asserts its lease
    assert not p.gone(2)


def test_a_beacon_seen_alive_makes_a_peer_seen():
    p = _peer()
    p.liveliness(1)
    assert p.gone(0)  # seen through its beacon, and its stream has no writer
