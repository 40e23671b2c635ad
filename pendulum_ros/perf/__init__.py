"""Performance: loop timing in the nodes' diagnostics and the figures of ``bench``.

- ``loopstats``: per-callback timing windows for the diagnostics;
- ``benchmarks``: latency, on-time and CPU figures, the targets and the table of ``bench``.
"""
