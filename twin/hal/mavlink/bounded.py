"""Tables keyed by something a peer controls (sources, signing streams, message names,
peers): each has a fixed cap with least-recently-used eviction, so that no peer can grow
the rig's memory."""

from __future__ import annotations

from collections import OrderedDict
from typing import Any

__all__ = ["BoundedTable"]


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
