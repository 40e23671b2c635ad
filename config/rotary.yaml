# Rotary pendulum of the thesis, ROS 2 parameter-file layout.
# Every node of the graph reads this one file; nested keys become dotted
# parameter names (model.K, lqr.Q, ...). Units are SI, angles in radians.
# Sources are the thesis sections named in the comments; "assumption" marks a
# value the thesis does not give (replace it by identifying your rig).
/**:
  ros__parameters:
    system: rotary
    joints: [arm, pendulum]         # arm joint (rad), pendulum joint (rad)
    sample_period: 0.005            # s, thesis 2.1
    input_limit: 1.0                # |u| <= 1, normalized motor voltage
    travel_limit: 6.283185307179586 # rad either side of the start (one turn); assumption

    encoder:
      position_per_count: 8.5719e-4 # rad per count, k_theta, thesis 2.1
      angle_per_count: -3.1403e-3   # rad per count, k_phi, thesis 2.1
      noise_std: [0.0, 0.0]         # extra white noise on [position, angle]

    # Nonlinear model (2.13)-(2.14), identified coefficients of table 2.3.
    model:
      K: 108.6         # rad/s^2, motor constant
      K1: 0.0335       # arm <- pendulum interaction
      K2: 1.7485       # pendulum <- arm interaction
      b: 3.41          # 1/s, arm viscous friction (and motor dynamics)
      mu: 0.246        # rad/s^2, arm Coulomb friction
      omega_n: 8.83    # rad/s
      delta: 0.198     # 1/s
      mu_p: 0.2        # rad/s^2
      coulomb_velocity_epsilon: 1.0e-3   # rad/s, width of the smoothed sgn

    # Coulomb-free design coefficients, recovered from the printed (2.24) by
    # scripts/recover_design_model.py (they reproduce (2.24), (2.28) and the
    # printed Kalman-Bucy gain; the printed (2.17)-(2.18) reproduce neither).
    design_model:
      source: "recovered from thesis (2.24)"
      K: 108.5494
      K1: 0.03354
      K2: 1.7406
      b: 3.3851
      omega_n: 8.8100
      delta: 0.2100

    # LQ with integral action, 4.1.1; extended state [thetadot, theta, phidot, phi-pi, x_I].
    lqr:
      Q: [1.0, 10.0, 1.0, 30.0, 20.0]   # diagonal
      R: 4.0
      conservative_Q: [1.0, 0.01, 1.0, 60.0, 0.6]   # repeated swing-up set, 4.1.1
      conservative_R: 4.0
      reference_rate_limit: 14.0    # rad/s, 4.1.1

    # State estimators, 4.1.2; outputs y = [phi, theta].
    estimator:
      kind: kalman                  # kalman | place  (the linear observer used near upright)
      place_poles: [-60.0, -56.0, -32.0, -24.0]
      kalman_Q: [8.0, 0.004, 8.0, 0.004]
      kalman_R: [1.0e-6, 1.0e-6]

    # Double-loop dynamic controller, 4.2 (numerator/denominator, highest power first).
    dynamic:
      C_phi_num: [9.866, 130.2, 321.3]
      C_phi_den: [1.0, 50.62, -23.34]
      C_x_num: [-0.3857, -0.4285]
      C_x_den: [1.0, 5.556]
      F_corners: [9.947, 8.977, 3.286, 1.109]   # rad/s, F = prod 1/(s/w + 1)

    # Swing-up laws, chapter 3; amplitudes are normalized input.
    swingup:
      energy_u_max: 0.16            # (3.3)
      energy_target_u_max: 0.26     # (3.4)
      energy_target_overshoot: 2.0  # E0 in (rad/s)^2 of the normalized energy; assumption (tuned)
      energy_target_hysteresis: 1.0 # (rad/s)^2; assumption (tuned)
      zero_speed_u_max: 0.5         # (3.5); thesis 0.26 stalls near 2.4 rad on this model
      zero_angle_u_max: 0.20        # (3.6)
      sine_amplitude: 0.29          # (3.9)
      sine_frequency: 9.6           # rad/s, (3.9); used when sine_use_resonance is false
      sine_phase: 0.0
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
