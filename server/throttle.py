"""A sliding-window count of attempts per key (failed logins, audited refusals).

:meth:`Throttle.take` checks and counts in one step under one lock, so parallel callers cannot
all pass a check made before any of them was counted: a login is counted before its password is
checked and given back if it succeeds (when the check came first and the count after a failure,
55 parallel logins had their passwords checked against a limit of 50).
"""

from __future__ import annotations

import threading
import time
from collections import defaultdict, deque

#: Default sliding window of the counts [s].
THROTTLE_WINDOW_S = 300.0


class Throttle:
    """At most ``limit`` attempts per key in any ``window_s``; one more is refused with the wait [s]."""

    def __init__(self, limit: int, window_s: float = THROTTLE_WINDOW_S) -> None:
        self.limit, self.window_s = limit, window_s
        self._attempts: dict[str, deque[float]] = defaultdict(deque)
        self._lock = threading.Lock()
        self._swept = time.monotonic()

    def take(self, key: str) -> int:
        """Count one attempt for ``key`` and return 0, or, with ``limit`` attempts in the window, the wait [s]."""
        now = time.monotonic()
        with self._lock:
            if now - self._swept > self.window_s:  # forget the keys whose attempts have all left the window
                self._swept = now
                for stale in [k for k, q in self._attempts.items() if not q or q[-1] < now - self.window_s]:
                    del self._attempts[stale]
            q = self._attempts[key]
            while q and q[0] < now - self.window_s:
                q.popleft()
            if len(q) >= self.limit:
                return max(1, int(q[0] + self.window_s - now) + 1)
            q.append(now)
            return 0

    def give_back(self, key: str) -> None:
        """Uncount one attempt of ``key`` (it succeeded, or another throttle refused it)."""
        with self._lock:
            q = self._attempts.get(key)
            if q:
                q.pop()
            if not q:
                self._attempts.pop(key, None)

    def clear(self, key: str) -> None:
        with self._lock:
            self._attempts.pop(key, None)
