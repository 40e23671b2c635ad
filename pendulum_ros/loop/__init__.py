"""The loop: every per-sample rule of the graph, as ROS-free classes with ``step``-style methods.

One module per node's core (the node in ``pendulum_ros.nodes`` only converts and publishes):

- ``driver``: the driver's rules (``DriverSafety``: e-stop, homing, command watchdog, travel limits);
- ``estimators``: the estimator node's ``StateEstimator`` (EKF + linear observer near the upright);
- ``lqr``, ``dynamic``, ``balance``: the controller nodes' LQ and dynamic controllers and the
  ``BalanceRunner`` that decides per sample what they do (reset, freeze, integrate, track);
- ``swingup``: the five swing-up laws of chapter 3 and the interception (3.10);
- ``supervisor``: the supervisor node's mode machine (``Supervisor``);
- ``closed_loop``: the whole loop in one process, sample for sample as the graph runs it;
- ``kernels``: the dynamic controller's per-sample arithmetic, compiled (numba).
"""
