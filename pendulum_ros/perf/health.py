"""The rules of a node's diagnostics status that are not the node's own (no ROS).

- :func:`diagnostic_text`: the text of one ``KeyValue``: a float with 4 significant digits, a
  value not known yet (NaN, ±inf: no sample, no answer so far) ``"n/a"``, never ``"nan"``.
- :class:`TripWatch`: running counters of trouble (the driver's watchdog trips, late answers, a
  supervisor's late controller answers); a status window in which one of them grew is at least
  WARN and names the growth, and the next window without growth is back to the node's own level.
"""

from __future__ import annotations

import math
from typing import Callable, Mapping

#: diagnostic_msgs/DiagnosticStatus levels
OK, WARN, ERROR = 0, 1, 2
#: the text of a value not known yet
UNKNOWN = "n/a"


def diagnostic_text(value: object) -> str:
    """The ``KeyValue.value`` text of ``value`` (floats: 4 significant digits; NaN/inf: ``"n/a"``)."""
    if isinstance(value, float):
        return f"{value:.4g}" if math.isfinite(value) else UNKNOWN
    return str(value)


class TripWatch:
    """WARN for a status window in which a counter of trouble grew (see the module docstring).

    ``counters()`` returns running totals by name (they only grow). The baseline starts at 0:
    trouble counted before the first status counts in the first window.
    """

    def __init__(self, counters: Callable[[], Mapping[str, float]]) -> None:
        self.counters = counters
        self._last: dict[str, float] = {}

    def grown(self) -> str:
        """What grew since the previous call, e.g. ``"watchdog_trips +2"`` ("" when nothing did)."""
        now = {k: float(v) for k, v in self.counters().items()}
        grew = [(k, v - self._last.get(k, 0.0)) for k, v in now.items() if v > self._last.get(k, 0.0)]
        self._last = now
        return ", ".join(f"{k} +{d:g}" for k, d in grew)

    def level(self, level: int, message: str) -> tuple[int, str]:
        """The node's own (level, message), raised to WARN in a window where a counter grew."""
        grew = self.grown()
        if not grew:
            return level, message
        return max(level, WARN), f"{message}; {grew} in the last status period"
