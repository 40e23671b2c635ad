# Cart-and-pole ("linear pendulum") of the thesis, ROS 2 parameter-file layout.
# Every node of the graph reads this one file; nested keys become dotted
# parameter names (model.K, lqr.Q, ...). Units are SI, angles in radians.
# Sources are the thesis sections named in the comments; "assumption" marks a
# value the thesis does not give (replace it by identifying your rig).
/**:
  ros__parameters:
    system: linear
    joints: [cart, pendulum]        # position joint (m), pendulum joint (rad)
    sample_period: 0.001            # s, thesis 2.1
    input_limit: 1.0                # |u| <= 1, normalized motor voltage
    travel_limit: 1.0               # m either side of the start; assumption (no rail length in the thesis)

    encoder:
      position_per_count: 2.0e-5    # m per count; assumption (thesis gives none)
      angle_per_count: -3.1403e-3   # rad per count; assumed equal to the rotary rig's k_phi
      noise_std: [0.0, 0.0]         # extra white noise on [position, angle]

    # Nonlinear model (2.11)-(2.12), identified coefficients of table 2.3.
    model:
      K: 5.98          # m/s^2, motor constant
      K1: 0.00537      # m/rad, pendulum -> cart interaction
      K2: 15.57        # rad/m, cart -> pendulum interaction
      b: 3.42          # 1/s, cart viscous friction (and motor dynamics)
      mu: 0.245        # m/s^2, cart Coulomb friction
      omega_n: 10.84   # rad/s, pendulum natural frequency
      delta: 0.098     # 1/s, pendulum viscous damping
      mu_p: 0.184      # rad/s^2, pendulum Coulomb friction
      coulomb_velocity_epsilon: 1.0e-3   # m/s or rad/s, width of the smoothed sgn

    # Coulomb-free coefficients of the design model, (2.15)-(2.16). The printed
    # A, B (2.19), poles (2.23) and the gains of chapter 4 come from these.
    design_model:
      source: "thesis (2.15)-(2.16)"
      K: 5.98
      K1: 0.006
      K2: 14.13
      b: 3.93
      omega_n: 10.840171    # sqrt(117.51)
      delta: 0.27           # 2*delta = 0.54

    # LQ with integral action, 4.1.1; extended state [xdot, x, phidot, phi-pi, x_I].
    lqr:
      Q: [1.0, 6.0, 1.0, 4.0, 20.0]   # diagonal
      R: 6.0
      conservative_Q: [1.0, 0.6, 1.0, 8.0, 2.0]   # assumption (thesis has none for this rig)
      conservative_R: 6.0
      reference_rate_limit: 0.5     # m/s; assumption (thesis gives 14 rad/s for the rotary rig)

    # State estimators, 4.1.2; outputs y = [phi, x].
    estimator:
      kind: kalman                  # kalman | place  (the linear observer used near upright)
      place_poles: [-42.0, -39.0, -36.0, -24.0]
      kalman_Q: [1.0, 0.001, 1.0, 0.001]
      kalman_R: [1.0e-7, 1.0e-7]

    # Double-loop dynamic controller, 4.2 (numerator/denominator, highest power first).
    dynamic:
      C_phi_num: [6.302, 94.68, 263.2]
      C_phi_den: [1.0, 19.11, -9.661]
      C_x_num: [-4.4, -13.33]
      C_x_den: [1.0, 33.33]
      F_corners: [11.341, 11.113, 3.683, 3.030]   # rad/s, F = prod 1/(s/w + 1)

    # Swing-up laws, chapter 3; amplitudes are normalized input.
    swingup:
      energy_u_max: 0.6             # (3.3); thesis 0.5 arrives too fast on this model (test_swingup_amplitudes)
      energy_target_u_max: 0.55     # (3.4); thesis: none for this rig (tuned)
      energy_target_overshoot: 2.0  # E0 in (rad/s)^2 of the normalized energy; assumption (tuned)
      energy_target_hysteresis: 1.0 # (rad/s)^2; assumption (tuned)
      zero_speed_u_max: 0.85        # (3.5); thesis 0.6 stalls near 2.5 rad on this model
      zero_angle_u_max: 0.7         # (3.6)
      sine_amplitude: 0.85          # (3.8)
      sine_frequency: 11.0          # rad/s, (3.8); used when sine_use_resonance is false
      sine_phase: 3.141592653589793
      sine_use_resonance: true      # frequency from the model's downward resonance (3.7), not sine_frequency

    # Interception, 3.3: hard switch inside hard_angle; soft blend (3.10)
    # between soft_outer and soft_inner (distance |phi - pi|).
    interception:
      hard_angle: 0.5235987755982988    # pi/6
      soft_outer: 0.5235987755982988    # pi/6
      soft_inner: 0.2617993877991494    # pi/12

    # Supervisor mode machine: fall detection and repeated swing-up (4.3.2).
    supervisor:
      fall_angle: 1.0471975511965976    # pi/3: balance lost beyond this |phi - pi|
      catch_hold: 0.25                  # s inside the full-control region before "balance"
      fallen_hold: 0.2                  # s of u = 0 after a fall
      auto_reswing: true
      reswing_law: energy_target        # valid from any state (3.1.1)
