"""Who may feed the loop, and which stamps it takes: the rules of an exclusive input, without ROS.

**One publisher per input.** The driver applies commands from exactly one publisher, its own
namespace's supervisor; the supervisor takes ``joint_states``, ``state_estimate`` and each
controller's answers from exactly one publisher each. :class:`ExclusiveInput` decides from the
input's matched-publisher count (cheap, asked per message and per tick) and, whenever that
count changes, from the graph's list of publishers on the topic (:class:`Publisher`: node name
and gid): a message is used only while the topic has exactly one publisher and that one is
verified (the expected node, when one is expected). A DDS reader takes data only from writers
it has matched, and the count includes a writer from its match on, so a new publisher's first
message already finds the count changed. A second publisher, or a sole publisher that is not
the expected node, is a *violation*: its reason names the topic and the publishers (a second
graph in the same namespace is named as such), the caller latches its e-stop / FAULT, and no
message is used until one verified publisher is alone again. This stops accidents (a test
node, a second graph, a forgotten ``ros2 topic pub``), not an attacker who impersonates the
supervisor: that needs DDS security (msg_docs/graph.md, "Exclusive inputs").

**Stamps advance as the sample clock does.** :class:`SampleStamps`: a sample's stamp must be a
later multiple of the sample period than the last one taken, at most ``max_gap`` samples
later (lost samples make gaps; a stamp from nowhere does not); otherwise it is refused and
counted, and the last good stamp stays the reference. The first stamp of a verified publisher
is taken wherever it is (a real-time driver's stamps carry the ROS clock).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence


@dataclass(frozen=True)
class Publisher:
    """A publisher on a topic as the ROS graph lists it."""

    node: str  # fully qualified node name ("/rig_a/supervisor"); "" while the graph does not know it
    gid: bytes


def full_node_name(namespace: str, name: str) -> str:
    """``/ns`` + ``name`` -> ``/ns/name`` (the root namespace ``/`` gives ``/name``)."""
    return f"{namespace.rstrip('/')}/{name}" if name else ""


#: How a reason names a publisher the graph has no node name for yet (a later reason names it)
UNNAMED = "(a node the graph does not name yet)"

#: Wall seconds between two graph look-ups while the input is not verified (a sole publisher the
#: graph does not name yet, or more than one)
LOOKUP_PERIOD = 0.01


@dataclass
class ExclusiveInput:
    """Whether an input's messages come from its one publisher.

    Parameters
    ----------
    topic : the input's full name (for the reason)
    expected : the fully qualified node name that alone may publish; "" = whichever node is alone
    """

    topic: str
    expected: str = ""
    count: int = 0  # matched publishers at the last look
    verified: bool = False  # one publisher, and the graph says it is the right one
    publisher: Publisher | None = None  # the verified one
    violation: str = ""  # the reason of the last violation ("" none)
    unused: int = 0  # messages not used (another publisher, or not verified yet)
    _next_lookup: float = -math.inf

    def message(self, count: int, publishers: Callable[[], Sequence[Publisher]], now: float) -> bool:
        """A message arrived while the input had ``count`` matched publishers: whether to use it
        (a message not used is counted in ``unused``)."""
        self.poll(count, publishers, now)
        if self.verified:
            return True
        self.unused += 1
        return False

    def poll(self, count: int, publishers: Callable[[], Sequence[Publisher]], now: float) -> str:
        """The matched-publisher count now (a message, a tick): the graph is asked when the count
        changed, and every ``LOOKUP_PERIOD`` s while the input is not verified.
        Returns the violation's reason ("" none)."""
        if count != self.count:
            self.count, self.verified, self._next_lookup = count, False, -math.inf
        if not self.verified and count > 0 and now >= self._next_lookup:
            self.check(publishers(), count)
            # unverified (not named yet, or crowded: the graph's list lags behind a writer that
            # left too): asked again shortly, so the input resumes once one publisher is alone
            self._next_lookup = math.inf if self.verified else now + LOOKUP_PERIOD
        return self.violation

    def check(self, publishers: Sequence[Publisher], count: int | None = None) -> str:
        """The graph's publishers on the topic now, and the reader's matched count (the graph's
        list can lag behind it: a writer DDS matched before the graph names its node): "" when
        the input is fine (then the sole, expected publisher is verified); else the violation's
        reason (also in ``violation``)."""
        reason = ""
        unnamed = max(0, (count or 0) - len(publishers))
        publishers = [*publishers, *(Publisher("", b"") for _ in range(unnamed))]
        if len(publishers) > 1:
            reason = self._crowded(publishers)
        elif publishers and publishers[0].node and self.expected and publishers[0].node != self.expected:
            reason = f"foreign publisher on {self.topic}: {publishers[0].node} (only {self.expected} may publish)"
        self.verified = not reason and len(publishers) == 1 and bool(publishers[0].node)
        self.publisher = publishers[0] if self.verified else None
        if reason:
            self.violation = reason
        return reason

    def _crowded(self, publishers: Sequence[Publisher]) -> str:
        names = sorted(p.node or UNNAMED for p in publishers)
        same = self.expected or names[0]
        if all(n == same for n in names):
            return f"a second graph in the same namespace: {len(names)} nodes named {same} publish {self.topic}"
        only = self.expected or "one"
        return f"{len(names)} publishers on {self.topic}: {', '.join(names)} (only {only} may publish)"

    def reset(self) -> None:
        """After an operator's reset: the graph is looked at afresh (a violation still there is found again)."""
        self.violation, self.verified, self.count, self._next_lookup = "", False, 0, -math.inf


@dataclass
class SampleStamps:
    """The stamps a sample input takes: later multiples of the sample period ``dt_ns``.

    A stamp off the sample grid, not later than the last one taken, or negative is refused and
    counted. A jump of more than ``max_gap`` samples (a stamp from nowhere; 100 samples is
    0.1 s on the linear rig, 0.5 s on the rotary one) is refused too, unless the next stamp
    continues from it (within ``max_gap``): a publisher that really went on (lost samples, a
    frozen reader catching up) is followed from its second sample, a lone stamp from far away
    never.

    Where the stamps start: :meth:`restart` says a new publisher was verified (the input's one
    expected node, alone: ``loop.inputs.ExclusiveInput``; a new driver starts a new run). Its
    first stamp is taken wherever it is on the grid: a real-time driver stamps with the ROS
    clock (epoch + k dt, msg_docs/driver.md), a lockstep one from 0. Before any restart (no
    verified publisher yet: the input is crowded, or the graph does not name the node) the
    first stamp must be near 0 like lockstep's, else it is a jump followed from the second
    sample on. So a stranger's stamps never set the reference: while a second publisher is
    on the input no publisher is verified, no restart happens, and each far stamp is judged
    against the last good one (refused; ``test_exclusive.py`` spoofs 1e6 s, 5 s, -100 s and
    2**31-1 s).
    """

    dt_ns: int
    max_gap: int = 100
    last: int | None = None
    refused: int = 0
    _jump: int | None = None  # a refused far stamp a continuation would confirm
    _anywhere: bool = False  # restarted: the next stamp on the grid is taken wherever it is

    def take(self, stamp_ns: int) -> bool:
        """Whether the sample stamped ``stamp_ns`` is taken (False: refused and counted)."""
        k, rest = divmod(stamp_ns, self.dt_ns)
        if min(rest, self.dt_ns - rest) * 1000 > self.dt_ns:  # off the grid by more than 0.1 %
            return self._refuse(None)
        k += rest * 2 > self.dt_ns
        if self._anywhere and k >= 0:
            self._anywhere = False
            return self._accept(k)
        last = -1 if self.last is None else self.last  # before the first: as if sample -1 was taken
        if 0 < k - last <= self.max_gap:
            return self._accept(k)
        if self._jump is not None and 0 < k - self._jump <= self.max_gap:
            return self._accept(k)  # the far stamp was the publisher's own clock going on
        return self._refuse(k if k > last else None)

    def _accept(self, k: int) -> bool:
        self.last, self._jump = k, None
        return True

    def _refuse(self, jump: int | None) -> bool:
        self.refused += 1
        self._jump = jump
        return False

    def restart(self) -> None:
        """A new verified publisher: its first stamp on the grid is taken wherever it is."""
        self.last, self._jump, self._anywhere = None, None, True
