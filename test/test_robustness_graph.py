"""Killing and restarting nodes of the real graph: the plant goes safe, nothing hangs."""

import time

from graph_harness import Graph
from rclpy.qos import QoSProfile, ReliabilityPolicy

from hopper_msgs.msg import HopperState, LegSensors, TorqueCommand
from hopper_runtime.node import LEASE
from hopper_sim.hybrid import HybridSimulator
from hopper_sim.model import Phase, State
from hopper_sim.params import load_yaml_section, params_from_yaml

QOS = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)


def _t(m):
    return m.header.stamp.sec + m.header.stamp.nanosec * 1e-9


def _start_graph(g):
    """Plant, estimator, controller. Without commands the lockstep plant runs on at 0.25 x real
    time here: restarting a Python node takes about a second of wall time, and at real-time
    pace the hopper would by then sink below the paper law's minimum hopping height (about
    2 cm apex, below which its hops decay: docs/graph.md), which is not what these tests are
    about."""
    from hopper_bringup.config import default_config

    cfg = str(default_config())
    procs = {"plant": g.start("hopper_sim", "plant", "--params-file", cfg,
                              "-p", "degraded_pace:=0.25")}
    for name in ("estimator", "controller"):
        procs[name] = g.start("hopper_control", name, "--params-file", cfg)
    return cfg, procs


def _streams(g):
    """The plant's truth, its sensor samples and the commands, as they arrive."""
    return (g.collect(HopperState, "/hopper/sim/truth", QOS),
            g.collect(LegSensors, "/hopper/sensors", QOS),
            g.collect(TorqueCommand, "/hopper/torque_command", QOS))


def _apexes(truth, t0, t1):
    """Apex heights (z max of each flight) in the truth stream between t0 and t1."""
    out, best = [], None
    for m in truth:
        if not t0 <= _t(m) <= t1:
            continue
        if m.phase == HopperState.FLIGHT:
            best = m.body_height if best is None else max(best, m.body_height)
        elif best is not None:
            out.append(best - 0.595)
            best = None
    return out


def _replayed_flight(truth, sensors, t_sample, cfg):
    """The first flight after the period that ends at sample time ``t_sample``, simulated on
    the plant's own model from its true state at that period's start, with the torque each
    sensor sample says was commanded for its period, as the plant steps: the body heights at
    the flight's sample times, simulated and recorded, and the model's l0."""
    params = params_from_yaml(cfg)
    dt = 1.0 / float(load_yaml_section(cfg, "plant")["control_rate"])
    start = max((m for m in truth if _t(m) < t_sample - 1e-6), key=_t)
    t_from = _t(start)
    sim = HybridSimulator(params)
    sim.reset(State(start.body_height, start.body_velocity, start.actuator_length,
                    start.actuator_velocity), Phase(start.phase), t=_t(start))
    recorded = {round(_t(m), 6): m for m in truth}
    model, seen, flown = [], [], False
    for s in sorted((m for m in sensors if _t(m) > t_from + 1e-6), key=_t):
        sim.set_input(s.commanded_torque)
        sim.advance(dt)
        flying = sim.phase == Phase.FLIGHT
        if flown and not flying:
            break
        if flying:
            flown = True
            model.append(sim.state.z)
            seen.append(recorded[round(_t(s), 6)].body_height)
    return model, seen, params.l0


def _pause(g, on: bool) -> float:
    """The plant's ~/pause service (std_srvs/SetBool), called from the test's node; returns the
    sample time it paused (or ran on) at."""
    from std_srvs.srv import SetBool

    if not hasattr(g, "pause_client"):
        g.pause_client = g.rcl().create_client(SetBool, "/plant/pause")
    assert g.pause_client.wait_for_service(timeout_sec=10)
    # the call is asked again if no answer came in 10 s (a loaded host's whole suite once left
    # one unanswered; pausing or running on twice is the same as once)
    for _ in range(3):
        done = g.pause_client.call_async(SetBool.Request(data=on))
        if g.spin_until(done.done, timeout=10):
            break
    assert done.done() and done.result().success
    return float(done.result().message.split("t = ")[1].split()[0])


def _assert_resumed(apexes):
    """Hopping is back: it goes on, and grows again from its lowest hop (the paper's law at
    taubar 1.2 Nm climbs back slowly from low hops, about 2-3 mm a hop)."""
    assert len(apexes) >= 12, apexes
    low = min(apexes)
    assert apexes[-1] > low + 0.01, apexes
    assert apexes[-1] > apexes[-4] > apexes[-7], apexes


def test_controller_killed_mid_stance_then_restarted(tmp_path):
    g = Graph(tmp_path)
    try:
        truth, sensors, commands = _streams(g)
        cfg, procs = _start_graph(g)
        # Mid-stance, for sure: this process sees the streams tens of ms late, and at 2x real
        # time that is a good part of a 0.16 s stance, so the plant is paused (its service),
        # and the controller is killed only if the plant holds before maximum compression
        # (else it runs on to the next stance). The whole thrust then goes missing.
        for _attempt in range(10):
            # early in the compression (below -0.3 m/s of the -1.45 at touchdown): paused at
            # its end, so much of the stance's thrust had gone in that the flight after came out
            # only 5-9 % lower in two of four fresh-clone runs
            assert g.spin_until(lambda: truth and truth[-1].hop >= 4 and commands
                                and _t(truth[-1]) - _t(truth[0]) > 1.2  # a hop of history
                                and truth[-1].phase == HopperState.STANCE
                                and truth[-1].body_velocity < -0.3, timeout=120)
            t_paused = _pause(g, True)
            # the streams catch up with the plant: its last sample is the one it paused at
            assert g.spin_until(lambda t=t_paused: _t(truth[-1]) >= t - 1e-6, timeout=30)
            if truth[-1].phase == HopperState.STANCE and truth[-1].body_velocity < -0.3:
                break
            _pause(g, False)
            assert g.spin_until(lambda: truth[-1].phase == HopperState.FLIGHT, timeout=30)
        else:
            raise AssertionError("the plant never held before maximum compression")
        g.kill(procs["controller"])
        t_kill = _t(truth[-1])  # the sample the plant holds at
        wall_kill = time.monotonic()
        _pause(g, False)
        # the plant waits for the dead controller until its liveliness lease expires (the
        # process is gone; its writers stay in the graph a while), then runs on at zero torque
        assert g.spin_until(lambda: _t(sensors[-1]) > t_kill + 0.06, timeout=30)
        # the lease, the plant's look, and this process's own lag in seeing the degraded
        # samples: 7.6 s once, with the rest of the suite on the other core (a plant that fell
        # back on the participant's lease, 20 s in Fast DDS, would still fail)
        degraded_after = time.monotonic() - wall_kill
        assert degraded_after < 2 * LEASE, degraded_after
        # the last sample the controller answered, from the plant's own record: a sample
        # carries the torque commanded for the period that ends there, so an answer to the
        # sample at t is in the one at t + dt (zero from the first period without one). The
        # commands this process heard need not be all of them: a dying writer's last ones
        # can miss a lagging reader (on a loaded host it lost the last 0.29 s once), so
        # those it heard are only checked against the plant's record
        dt = 1.0 / float(load_yaml_section(cfg, "plant")["control_rate"])
        by_time = {round(_t(m), 6): m for m in sensors}
        t_last = max(_t(m) for m in sensors if m.commanded_torque != 0.0) - dt
        assert t_kill - 0.005 <= t_last <= t_kill + 1e-6, (t_last, t_kill)
        heard = [c for c in commands if _t(c) <= t_last + 1e-6]
        assert heard and all(by_time[round(_t(c) + dt, 6)].commanded_torque == c.torque
                             for c in heard if round(_t(c) + dt, 6) in by_time)
        before = _apexes(truth, t_kill - 1.0, t_kill)
        assert before, (t_kill, _t(truth[0]))
        # restart at once: the hopper sinks while a new Python node starts and is discovered
        g.start("hopper_control", "controller", "--params-file", cfg)
        t_restart = _t(truth[-1])  # a lower bound too: the new controller acts only later
        after = [m for m in sensors if t_last < _t(m) <= t_restart]
        first = next(i for i, m in enumerate(after) if m.motor_torque == 0.0)
        assert _t(after[first]) - t_last < 0.05  # the first sample the controller missed
        assert all(m.motor_torque == 0.0 for m in after[first:])
        # the flight after the kill got no push for the rest of its stance: lower, and the
        # plant's own model with zero torque from the first period the controller missed (how
        # much lower depends on how much of the stance's thrust had gone in)
        assert g.spin_until(lambda: _t(truth[-1]) > t_restart + 10.0, timeout=180)
        passive = _apexes(truth, t_kill, t_kill + 0.8)
        assert passive and passive[0] < before[-1], (before, passive)
        model, seen, l0 = _replayed_flight(truth, sensors, _t(after[first]), cfg)
        assert len(model) > 100 and max(abs(a - b) for a, b in zip(model, seen)) < 1e-9
        assert abs(max(model) - l0 - passive[0]) < 1e-9, (max(model), passive)
        _assert_resumed(_apexes(truth, t_restart, t_restart + 10.0))
        assert any(m.motor_torque > 0.5 for m in sensors if _t(m) > t_restart)
    finally:
        codes = g.close()
    assert codes["plant#0"] == 0 and codes["estimator#1"] == 0 and codes["controller#3"] == 0


def test_estimator_killed_and_restarted(tmp_path):
    g = Graph(tmp_path)
    try:
        truth, sensors, commands = _streams(g)
        cfg, procs = _start_graph(g)
        assert g.spin_until(lambda: truth and truth[-1].hop >= 3 and commands, timeout=120)
        g.kill(procs["estimator"])
        wall_kill = time.monotonic()
        t_kill = _t(truth[-1])  # a lower bound: this process sees the streams late
        # the controller has no state to answer; the plant waits for the estimator until its
        # liveliness lease expires, then runs on with zero torque
        # (this process may lag the graph by seconds on a busy machine: wait for the degraded
        # samples themselves, not for a sample time past the kill)
        assert g.spin_until(lambda: len(sensors) > 101 and _t(sensors[-1]) > t_kill + 0.3
                            and all(m.motor_torque == 0.0 for m in sensors[-101:]), timeout=30)
        # the lease, the plant's look, and this process's own lag in seeing 100 degraded
        # samples: 7.4 s once, with a second graph and a benchmark running beside the suite
        assert time.monotonic() - wall_kill < 2 * LEASE
        # read from the sensor stream itself (the commands reach this process on their own
        # topic, in their own time): the samples with torque end, and every one after is
        # zero torque; each of the last ones with torque answers a command the controller sent
        after = [m for m in sensors if _t(m) >= t_kill - 0.005]
        pushed = [i for i, m in enumerate(after) if m.motor_torque != 0.0]
        assert pushed, "no answered sample after the kill: t_kill was not a lower bound"
        degraded = after[pushed[-1] + 1:]
        assert len(degraded) > 100 and all(m.motor_torque == 0.0 for m in degraded)
        t_answered = _t(after[pushed[-1]]) - 0.001  # a sample reports the torque of the
        # period before it, the command stamped with the previous sample
        assert g.spin_until(lambda: max(_t(c) for c in commands) >= t_answered - 1e-6, 30), \
            "a sample carried torque that no command gave"
        g.start("hopper_control", "estimator", "--params-file", cfg)
        t_restart = _t(truth[-1])
        assert g.spin_until(lambda: _t(truth[-1]) > t_restart + 10.0, timeout=180)
        _assert_resumed(_apexes(truth, t_restart, t_restart + 10.0))
        assert any(c.torque > 0.5 for c in commands if _t(c) > t_restart)  # pushing again
    finally:
        codes = g.close()
    assert codes["plant#0"] == 0 and codes["controller#2"] == 0 and codes["estimator#3"] == 0
