"""Sign-in throttling: a growing back-off per client address and per (address, user name)."""

from __future__ import annotations

import math
import threading
import time
from collections import OrderedDict
from collections.abc import Callable, Hashable
from dataclasses import dataclass

# sign-in throttling, per client address and per (client address, user name): a few free tries, then a
# back-off that doubles. Each try is counted before its password is checked, so tries sent together do
# not all reach the hash.
FREE_FAILURES = 5  # per (address, name): the fifth failure starts the back-off
ADDRESS_FREE_FAILURES = 20  # per address, whatever the names tried
FIRST_BACKOFF_S = 1.0
MAX_BACKOFF_S = 300.0
FORGET_AFTER_S = 3600.0
MAX_TRACKED = 10_000  # keys remembered; the least recently tried is forgotten first


class SignInThrottled(RuntimeError):
    def __init__(self, retry_after_s: float, per_user: bool = True, busy: bool = False) -> None:
        wait = math.ceil(retry_after_s)
        whom = "from this address for this user" if per_user else "from this address"
        why = f"another sign-in {whom} is being checked" if busy else f"too many failed sign-ins {whom}"
        super().__init__(f"{why}; retry in {wait} s")
        self.retry_after_s = retry_after_s


@dataclass
class _Failures:
    count: int = 0  # failed tries
    checking: int = 0  # tries counted, whose password is being checked
    blocked_until: float = 0.0
    last: float = 0.0


class SignInThrottle:
    """Growing back-off per key (a client address, or an address and a user name): `free` failures, then
    1 s, doubling up to 5 min. Never locks an account: the same user from another address, or after the
    back-off, may always try again."""

    def __init__(
        self,
        clock: Callable[[], float] = time.monotonic,
        max_tracked: int = MAX_TRACKED,
        free: int = FREE_FAILURES,
        at_once: int | None = None,
    ) -> None:
        self._clock = clock
        self._max_tracked = max_tracked
        self._free = free
        self._at_once = at_once  # tries of one key checked at the same time, past the free ones 1 (None: no bound)
        self._keys: OrderedDict[Hashable, _Failures] = OrderedDict()
        self._lock = threading.Lock()

    def __len__(self) -> int:
        return len(self._keys)

    def wait_s(self, key: Hashable) -> float:
        """How long the next try must wait (0: it may go now)."""
        now = self._clock()
        with self._lock:
            failures = self._current(key, now)
            return 0.0 if failures is None else max(0.0, failures.blocked_until - now)

    def begin(self, key: Hashable) -> tuple[float, bool]:
        """Count a try before its password is checked: (0.0, False), and the try is counted; or the wait in
        seconds and whether it is for another try of the key being checked, and it is not counted. Past the
        free tries only one try at a time is checked."""
        now = self._clock()
        with self._lock:
            failures = self._current(key, now) or _Failures()
            wait = max(0.0, failures.blocked_until - now)
            if wait > 0.0:
                return wait, False
            past_free = failures.count + failures.checking >= self._free
            full = self._at_once is not None and failures.checking >= self._at_once
            if failures.checking > 0 and (past_free or full):
                return FIRST_BACKOFF_S, True
            failures.checking += 1
            failures.last = now
            self._keep(key, failures)
            return 0.0, False

    def failed(self, key: Hashable) -> None:
        now = self._clock()
        with self._lock:
            failures = self._keys.pop(key, None) or _Failures()
            failures.checking = max(0, failures.checking - 1)
            failures.count += 1
            failures.last = now
            beyond = failures.count - self._free  # 0 at the last free failure: the back-off starts there
            if beyond >= 0:
                failures.blocked_until = now + min(FIRST_BACKOFF_S * 2.0 ** min(beyond, 30), MAX_BACKOFF_S)
            self._keep(key, failures)

    def succeeded(self, key: Hashable) -> None:
        """The try signed in: the key's failures are forgotten."""
        with self._lock:
            self._keys.pop(key, None)

    def release(self, key: Hashable) -> None:
        """The try ended unchecked, or signed in where its failures must stay (an address): uncounted."""
        with self._lock:
            failures = self._keys.get(key)
            if failures is not None:
                failures.checking = max(0, failures.checking - 1)

    def _current(self, key: Hashable, now: float) -> _Failures | None:
        failures = self._keys.get(key)
        if failures is not None and failures.checking == 0 and now - failures.last > FORGET_AFTER_S:
            del self._keys[key]
            return None
        return failures

    def _keep(self, key: Hashable, failures: _Failures) -> None:
        self._keys[key] = failures
        self._keys.move_to_end(key)
        while len(self._keys) > self._max_tracked:
            self._keys.popitem(last=False)
