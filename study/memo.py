"""``Recent``: the last few results of a computation by key, the least recently used forgotten first, shared
safely by the threads of one process (a Dask worker runs a sweep's cases in threads).

A leaf of the study (it imports nothing of it). The computation runs outside the lock, so two threads that
miss the same key at once both compute it and the later one's value is kept: the memory saves work, it
never decides what a result is (a key must name everything the value depends on).
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable
from typing import Any


class Recent:
    """At most ``size`` values by key (``get``), most recently used last."""

    def __init__(self, size: int):
        if size < 1:
            raise ValueError(f"a memory of {size} values")
        self.size = size
        self._values: OrderedDict = OrderedDict()
        self._lock = threading.Lock()

    def get(self, key: Hashable, compute: Callable[[], Any]) -> Any:
        """The value remembered for ``key``, else ``compute()`` remembered (an exception is raised, and
        nothing is remembered of it)."""
        with self._lock:
            if key in self._values:
                self._values.move_to_end(key)
                return self._values[key]
        value = compute()
        with self._lock:
            self._values[key] = value
            self._values.move_to_end(key)
            while len(self._values) > self.size:
                self._values.popitem(last=False)
        return value

    def clear(self) -> None:
        with self._lock:
            self._values.clear()

    def __len__(self) -> int:
        return len(self._values)
