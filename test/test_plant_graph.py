"""The plant node as a real process: lockstep determinism, garbage commands, latched info."""

import math

from graph_harness import REALTIME, Graph
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from hopper_msgs.msg import LegSensors, PlantInfo, TorqueCommand
from hopper_sim.params import HopperParams

N_SAMPLES = 600


def _commander(g):
    """The test's node, the QoS of the plant's streams, and a torque command publisher."""
    node = g.rcl()
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    return node, qos, node.create_publisher(TorqueCommand, "/hopper/torque_command", qos)


def _run_lockstep(tmp_path, seed: int, garbage: bool = False):
    g = Graph(tmp_path)
    try:
        node, qos, pub = _commander(g)
        samples: list[LegSensors] = []

        def answer(msg: LegSensors) -> None:
            samples.append(msg)
            t = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
            cmd = TorqueCommand()
            cmd.header.stamp = msg.header.stamp
            if garbage and len(samples) % 50 == 10:
                for bad in (math.nan, math.inf, 1e9):
                    junk = TorqueCommand(torque=bad)
                    junk.header.stamp = msg.header.stamp
                    pub.publish(junk)  # rejected: the plant still waits for a good one
                stale = TorqueCommand(torque=1.0)
                stale.header.stamp.sec = 1000  # from the future
                pub.publish(stale)
            cmd.torque = 0.8 * math.sin(7.0 * t)  # deterministic function of the sample time
            pub.publish(cmd)

        node.create_subscription(LegSensors, "/hopper/sensors", answer, qos)
        g.start("hopper_sim", "plant", "-p", f"seed:={seed}", "-p", "drop_height:=0.65")
        assert g.spin_until(lambda: len(samples) >= N_SAMPLES, timeout=60), len(samples)
        return g, samples
    except BaseException:
        g.close()
        raise


def _stream(samples):
    return [(m.header.stamp.sec, m.header.stamp.nanosec, m.body_height, m.actuator_length,
             m.motor_velocity, m.leg_length, m.motor_torque) for m in samples[:N_SAMPLES]]


def test_lockstep_is_deterministic_for_a_seed(tmp_path):
    streams = []
    for run in range(2):
        (tmp_path / str(run)).mkdir()
        g, samples = _run_lockstep(tmp_path / str(run), seed=7)
        streams.append(_stream(samples))
        codes = g.close()
        assert all(c == 0 for c in codes.values()), codes
    a, b = streams
    assert [s[:2] for s in a] == [s[:2] for s in b]
    assert max(abs(x - y) for ra, rb in zip(a, b) for x, y in zip(ra[2:], rb[2:])) <= 1e-12
    # the stream is a real hop: the body fell to the ground and the stamps advance by 1 ms
    assert min(s[2] for s in a) < 0.595 < a[0][2]
    assert a[1][1] - a[0][1] == 1_000_000


def test_garbage_commands_never_reach_the_integrator(tmp_path):
    g, samples = _run_lockstep(tmp_path, seed=1, garbage=True)
    try:
        from diagnostic_msgs.msg import DiagnosticArray

        diags = g.collect(DiagnosticArray, "/diagnostics")
        assert g.spin_until(lambda: len(diags) >= 2, timeout=10)
        values = {kv.key: kv.value for kv in diags[-1].status[0].values}
        # every applied torque is the good command of its step, never a NaN/inf/1e9 one
        assert all(math.isfinite(m.motor_torque) and abs(m.motor_torque) <= 1.78 for m in
                   samples)
        assert int(values["rejected_nonfinite"]) >= 2 * 10
        assert int(values["rejected_absurd"]) >= 10
        assert int(values["stale_stamp"]) >= 10
        assert int(values["timeouts"]) == 0
        info = []
        g.rcl().create_subscription(PlantInfo, "/hopper/plant_info", info.append, QoSProfile(
            depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))
        assert g.spin_until(lambda: bool(info), timeout=10)  # latched: arrives to a late joiner
        assert info[0].plant == "simulation" and "k" in info[0].parameter_names
    finally:
        codes = g.close()
    assert all(c == 0 for c in codes.values()), codes


def test_bad_parameter_names_itself_at_start_up(tmp_path):
    g = Graph(tmp_path)
    try:
        p = g.start("hopper_sim", "plant", "-p", "drop_height:=0.3", expect=2)
        p.popen.wait(timeout=30)
        assert p.popen.returncode == 2
        assert "drop_height = 0.3: allowed range is [l0 = 0.595" in p.stderr()
        p2 = g.start("hopper_sim", "plant", "-p", "m_b:=-1.0", expect=2)
        p2.popen.wait(timeout=30)
        assert p2.popen.returncode == 2 and "m_b = -1.0: allowed range is (0, inf)" in p2.stderr()
        # the plant's own parameters, refused by rclpy against their declared ranges and types
        for arg, why in (("control_rate:=5.0", "control_rate: allowed range is [10, 10000]"),
                         ("wait_for_subscribers:=abc", "wait_for_subscribers: an integer is "
                          "required")):
            p3 = g.start("hopper_sim", "plant", "-p", arg, expect=2)
            p3.popen.wait(timeout=30)
            assert p3.popen.returncode == 2, p3.stderr()
            assert f"bad parameter: {why}" in p3.stderr() and "Traceback" not in p3.stderr()
    finally:
        g.close()


@REALTIME
def test_realtime_mode_holds_a_command_then_drops_a_stale_one_to_zero(tmp_path):
    g = Graph(tmp_path)
    try:
        node, qos, pub = _commander(g)
        samples: list[LegSensors] = []
        sending = [True]

        def answer(msg: LegSensors) -> None:
            samples.append(msg)
            if sending[0]:
                cmd = TorqueCommand(torque=0.5)
                cmd.header.stamp = msg.header.stamp
                pub.publish(cmd)

        node.create_subscription(LegSensors, "/hopper/sensors", answer, qos)
        g.start("hopper_sim", "plant", "-p", "timing_mode:=realtime", "-p", "drop_height:=0.65")
        assert g.spin_until(lambda: len(samples) >= 400, timeout=60)
        held = samples[-100:]
        assert sum(1 for m in held if m.commanded_torque == 0.5) > 50  # the command is held
        # and applied inside eq. 3 (the free nut spins up, so the limit bites)
        assert all(0.0 <= m.motor_torque <= m.commanded_torque + 1e-12 for m in held)
        sending[0] = False
        n_stop = len(samples)
        t_stop = samples[-1].header.stamp.sec + samples[-1].header.stamp.nanosec * 1e-9
        assert g.spin_until(lambda: len(samples) >= n_stop + 300, timeout=60)
        late = [m for m in samples[n_stop:]
                if m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 > t_stop + 0.025]
        # zero within the 20 ms timeout; the motor then gives zero too, except where the nut
        # turns faster than the no-load speed (the spring drives it there from about 0.9 s of
        # this drop): eq. 3 leaves it only braking torque (a slow run read samples that late)
        assert late and all(m.commanded_torque == 0.0 for m in late), late
        w_hat = HopperParams().omega_hat
        for m in late:
            if abs(m.motor_velocity) < 0.95 * w_hat:  # the encoder's speed: a step's average
                assert m.motor_torque == 0.0, m
            else:
                assert m.motor_torque * m.motor_velocity <= 0.0, m
        # paced by the wall clock: sim time advances about as fast as wall time
        t = [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in samples]
        assert t[-1] - t[0] > 0.3
    finally:
        codes = g.close()
    assert all(c == 0 for c in codes.values()), codes
