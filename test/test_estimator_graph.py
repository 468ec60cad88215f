"""Estimator accuracy through the real graph: /hopper/state against the simulator's truth.

The graph runs composed and records a bag (the plant waits for the recorder, so the bag holds
every sample): a lockstep run gives the streams of separate processes bit for bit
(test_exact_lockstep_graph), and the recorder keeps up where a listener in this process would
fall behind the composed graph."""

import numpy as np
from graph_harness import Graph, run_cli

from hopper_msgs.msg import PhaseEvent

DURATION = 20.0


def _stamp(m):
    return m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec


def _streams(bag):
    from rosbags.highlevel import AnyReader

    topics = ("/hopper/sim/truth", "/hopper/state", "/hopper/events")
    out: dict[str, list] = {t: [] for t in topics}
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic in topics]
        for c, _t, raw in reader.messages(connections=conns):
            out[c.topic].append(reader.deserialize(raw, c.msgtype))
    return out["/hopper/sim/truth"], out["/hopper/state"], out["/hopper/events"]


def test_estimator_meets_its_targets_against_truth_over_20_s(tmp_path):
    bag = tmp_path / "run"
    res = run_cli(["run", "--duration", str(DURATION), "--record", str(bag), "--compose",
                   "--wall-limit", "300"])
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    truth, state, events = _streams(bag)
    n = int(DURATION * 1000)
    assert len(truth) >= n and len(state) >= n, (len(truth), len(state))
    tr = {_stamp(m): m for m in truth}
    pairs = [(tr[_stamp(s)], s) for s in state if _stamp(s) in tr][:n]
    assert len(pairs) == n  # the bag holds every sample
    phase_ok = np.mean([a.phase == b.phase for a, b in pairs])
    v_rms = float(np.sqrt(np.mean([(a.body_velocity - b.body_velocity) ** 2 for a, b in pairs])))
    assert phase_ok >= 0.99, phase_ok
    assert v_rms <= 0.02, v_rms
    # every true touchdown and liftoff detected exactly once, within 2 ms
    t_start, t_end = _stamp(pairs[0][0]), _stamp(pairs[-1][0])  # the window truth covers
    seq = [(_stamp(a), a.phase) for a, _ in pairs]
    true_td = [t for (t0, p0), (t, p) in zip(seq, seq[1:]) if p0 == 0 and p == 1]
    true_lo = [t for (t0, p0), (t, p) in zip(seq, seq[1:]) if p0 == 1 and p == 0]
    assert len(true_td) >= 30 and len(true_lo) >= 30
    # matched both ways away from the window's ends: a transition at truth's first sample is
    # not seen as one, but its event 1 ms later is in the window (the likely reason for the
    # one event too many, 46 against 45, seen beside two busy loops)
    lo, hi = t_start + 3_000_000, t_end - 3_000_000
    for kind, true in ((PhaseEvent.TOUCHDOWN, true_td), (PhaseEvent.LIFTOFF, true_lo)):
        found = [_stamp(e) for e in events if e.event == kind]
        for t in (t for t in true if lo < t <= hi):
            near = [f for f in found if abs(f - t) <= 2_000_000]
            assert len(near) == 1, (kind, t, near)
        for f in (f for f in found if lo < f <= hi):
            near = [t for t in true if abs(f - t) <= 2_000_000]
            assert len(near) == 1, (kind, f, near)
    # BOTTOM and APEX once per hop
    for kind in (PhaseEvent.BOTTOM, PhaseEvent.APEX):
        hops = [e.hop for e in events if e.event == kind]
        assert len(hops) == len(set(hops))


def test_an_estimator_parameter_out_of_its_declared_range_names_itself(tmp_path):
    """A value outside a parameter's declared range (ros2 param describe shows it) stops the
    node at start-up with the parameter and its range, exit code 2, as the nodes' own checks."""
    g = Graph(tmp_path)
    try:
        proc = g.start("hopper_control", "estimator", "-p", "min_dwell:=2.0", expect=2)
        assert proc.popen.wait(timeout=60) == 2
        assert "bad parameter: min_dwell: allowed range is [0, 1]" in proc.stderr(), \
            proc.stderr()
        assert "Traceback" not in proc.stderr()
    finally:
        g.close()
