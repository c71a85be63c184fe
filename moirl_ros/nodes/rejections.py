"""Logging rejected inputs of a stream without flooding the log or hiding a new problem."""

from __future__ import annotations

from collections.abc import Callable
import math
import re
import time


class RejectionLog:
    """Counts rejected messages of a stream, logs each kind of problem at most once per period.

    Each line says how many of that kind went unlogged meanwhile.

    Per kind, not per call site: a wrong length right after a NaN is still reported. The kind
    is the reason with its numbers blanked ('knot 5 is NaN' and 'knot 9 is NaN' are one kind)
    unless the caller names it.

    Args:
        log: writes one line (a logger's error or warning).
        what: what the stream carries, for the line ('JointState', 'effort command on /x').
        period_s: the least time between two lines of one kind.
        clock: monotonic seconds (a test's clock).
    """

    def __init__(self, log: Callable[[str], object], *, what: str, period_s: float,
                 clock: Callable[[], float] = time.monotonic):
        self._log = log
        self._what = what
        self._period_s = period_s
        self._clock = clock
        self._last: dict[str, tuple[float, int]] = {}  # kind -> (last logged, unlogged since)
        self.count = 0

    def reject(self, reason: str, *, kind: str | None = None) -> None:
        """Count one rejected message; log ``reason`` unless its kind was logged lately."""
        self.count += 1
        kind = re.sub(r'\d+(\.\d+)?', '#', reason) if kind is None else kind
        now = self._clock()
        last, unlogged = self._last.get(kind, (-math.inf, 0))
        if now - last < self._period_s:
            self._last[kind] = (last, unlogged + 1)
            return
        more = f', {unlogged} similar not logged' if unlogged else ''
        self._log(f'rejected {self._what} ({self.count} rejected so far{more}): {reason}')
        self._last[kind] = (now, 0)
