"""Rig I/O: what sits behind the driver node (ros2_control's hardware interface, in small).

- ``base``: the ``Backend`` interface, its ``Measurement`` and ``BackendError``;
- ``sim_backend``: the simulated rig; ``serial_backend``: a microcontroller bridge on a tty;
- ``backends``: a backend by name (the driver's ``backend`` parameter);
- ``serial_link``: the serial protocol (framing, CRC); ``bridge_emulator``: the bridge's firmware, emulated.
"""
