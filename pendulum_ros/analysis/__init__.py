"""Analysis: what a run leaves behind.

- ``bag``: rosbag2 bags written and read with ``rosbags`` (no ROS needed);
- ``plots``: thesis-style figures of a bag;
- ``report``: the design report of a rig YAML (linearization, poles, zeros, every gain).
"""
