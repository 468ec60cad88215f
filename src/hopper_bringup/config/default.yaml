# The embedded default configuration of the whole hopper graph: one file, every node's parameters.
# Model parameters (Table 1 of the paper) sit in the wildcard section so that the plant, the
# estimator and the controller all see the same robot.
/**:
  ros__parameters:
    m_b: 9.5            # kg, body incl. 5 kg of bar bells
    m_n: 0.25           # kg, ball nut
    m_t: 0.5            # kg, toe / unsprung mass
    k: 4000.0           # N/m, leg spring
    F_p: 5.0            # N, leg dry friction (stance)
    F_z: 1.5            # N, planarizer dry friction
    F_a: 0.0            # N, ball screw dry friction
    c: 5.5              # N s/m, spring damping
    tau_hat: 1.78       # N m, stall torque
    omega_hat_rpm: 2800.0  # rpm, no-load speed
    eta: 0.95           # ball screw efficiency
    s0: 0.608           # m, spring rest length
    l0: 0.595           # m, maximum leg length
    J: 0.00027          # kg m^2, motor + screw inertia
    lead: 0.005         # m/rev, ball screw lead
    p_min: 0.0          # m, nut end stop (actuator rest length)
    # s: DDS liveliness lease of the nodes' streams. A lockstep plant waits for its controller
    # and estimator (and a recorder) as long as they live, and takes a node for gone when its
    # lease expires (killed) or it leaves the graph. A process stopped (a debugger) for more
    # than about a third of this may be taken for gone: raise it for debugging.
    liveliness_lease: 5.0

plant:
  ros__parameters:
    control_rate: 1000.0      # Hz
    timing_mode: lockstep     # lockstep | realtime
    drop_height: 0.70         # m, body height of the drop from rest (>= l0)
    command_timeout: 0.02     # s (realtime): a command older than this is stale
    sensor_noise: true        # encoder quantisation + potentiometer noise
    seed: 1

estimator:
  ros__parameters:
    min_dwell: 0.02           # s, shortest phase that may end (no second touchdown in a hop)
    z_noise: 0.00001          # m, 1 sigma of the body-height measurement (encoder quantisation)
    marker_rate: 30.0         # Hz of sample time: the leg on /hopper/markers while listened (0: off)

controller:
  ros__parameters:
    law: paper                # paper | raibert | height
    taubar: 1.2               # N m, stance torque level (paper law)
    kp: 80.0                  # N m/m, flight PD stiffness on p
    kd: 10.0                  # N m s/m, flight PD damping
    state_timeout: 0.02       # s (realtime, hardware); no state for longer -> zero torque
