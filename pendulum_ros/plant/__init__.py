"""The plant: what the rig is and how it moves (no ROS).

- ``model``: the nonlinear equations of motion (2.11)-(2.14), linearization, transfer functions;
- ``sim``: the rig sampled at its period with ZOH input and quantized encoders (``RigSimulator``);
- ``identify``: the eight coefficients from experiment records (2.3);
- ``experiments``: the identification experiments (free, step, chirp) through a driver backend.
"""
