"""Performance: loop timing in the nodes' diagnostics and the ``bench`` harness (no ROS).

- ``loopstats``: per-callback timing windows for the diagnostics;
- ``benchmarks``: latency, on-time and CPU figures, the targets and the table of ``bench``;
- ``harness``: the ``bench`` measurements, each in processes of its own, the report and the JSON;
- ``processes``: child processes with hard deadlines (the harness's and the multi-process tests').
"""
