"""Active labelling time: the seconds a technician really spends on a capture.

Every interaction ticks the timer; the gap since the previous tick counts unless it is longer
than `idle_s` (lunch, a phone call), in which case the technician was away and it counts zero.
"""
from __future__ import annotations

import time
from typing import Callable

IDLE_S = 60.0


class ActiveTimer:
    """Accumulates active seconds between `start()` and `stop()`; `clock` is injectable for tests."""

    def __init__(self, idle_s: float = IDLE_S, clock: Callable[[], float] = time.monotonic) -> None:
        self.idle_s = idle_s
        self.clock = clock
        self.seconds = 0.0
        self._last: float | None = None

    def start(self) -> None:
        self.seconds = 0.0
        self._last = self.clock()

    def tick(self) -> None:
        """Record an interaction now."""
        now = self.clock()
        if self._last is not None:
            gap = now - self._last
            if 0.0 <= gap <= self.idle_s:
                self.seconds += gap
        self._last = now

    def stop(self) -> float:
        """End the measurement (counting up to now, idle rule applied); returns the total."""
        self.tick()
        self._last = None
        return self.seconds
