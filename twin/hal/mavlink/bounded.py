"""Tables keyed by something a peer controls (sources, signing streams, message names,
peers): each has a fixed cap with least-recently-used eviction; and logs of events a peer
can cause (sessions opened and ended, watchdog trips, faults fired): each keeps its newest
entries and counts the ones it dropped. No peer can grow the rig's memory."""

from __future__ import annotations

from collections import OrderedDict, deque
from typing import Any

__all__ = ["BoundedTable", "EventLog"]


class BoundedTable(OrderedDict):
    """A dict with a fixed number of entries; setting a new key evicts the least recently
    used one. ``touch`` marks a key as used."""

    def __init__(self, cap: int) -> None:
        super().__init__()
        self.cap = int(cap)
        self.evicted = 0

    def __setitem__(self, key: Any, value: Any) -> None:
        if key in self:
            self.move_to_end(key)
        super().__setitem__(key, value)
        while len(self) > self.cap:
            self.popitem(last=False)
            self.evicted += 1

    def touch(self, key: Any) -> None:
        """Mark ``key`` as the most recently used."""
        self.move_to_end(key)


class EventLog(deque):
    """A log of the newest ``cap`` events; ``dropped`` counts the older ones it let go
    (``len(log) + log.dropped`` is every event appended)."""

    def __init__(self, cap: int) -> None:
        super().__init__((), int(cap))
        self.dropped = 0

    def append(self, item: Any) -> None:
        """Add ``item``, dropping (and counting) the oldest entry when full."""
        if len(self) == self.maxlen:
            self.dropped += 1
        super().append(item)
