"""Rate-limited warnings: a flood of bad input costs a few log lines, not a full disk."""
from __future__ import annotations

import logging
import time
from collections import Counter
from typing import Any


class RateLimitedLog:
    """At most one line per ``period`` s per key; suppressed lines are counted in the next one."""

    def __init__(self, log: logging.Logger, period: float = 1.0):
        self.log, self.period = log, period
        self._last: dict[str, float] = {}
        self._suppressed: Counter = Counter()

    def warning(self, key: str, msg: str, *args: Any, exc_info: bool = False) -> None:
        now = time.monotonic()
        if now - self._last.get(key, -1e9) < self.period:
            self._suppressed[key] += 1
            return
        self._last[key] = now
        n = self._suppressed.pop(key, 0)
        if n:
            msg += f" [{n} similar suppressed]"
        self.log.warning(msg, *args, exc_info=exc_info)
