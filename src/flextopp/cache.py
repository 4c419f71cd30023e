"""One bounded, thread-safe cache for every cache of flextopp (the banded solver's structures,
the IPOPT NLPs and accepted option sets, a batch worker's robots).

Why not :func:`functools.lru_cache`: the keys are not the function's arguments (they are
made from NumPy arrays, which are not hashable, and leave out arguments that do not change
the value); the batch's robot cache is a mapping handed to :func:`build_case
<flextopp.app.casefile.build_case>`; and a Dask worker may run several threads, where
``lru_cache`` can build the same value twice.  Here a value is built once per key, outside
the cache's lock, so that threads building other keys (an NLP takes seconds) do not wait.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable, Iterator, MutableMapping
from typing import TypeVar

__all__ = ["BoundedCache"]

K = TypeVar("K", bound=Hashable)
V = TypeVar("V")


class _Build:
    """The lock of one key being built, and how many threads hold or wait for it."""

    __slots__ = ("lock", "users")

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.users = 0


class BoundedCache(MutableMapping[K, V]):
    """At most ``maxsize`` entries; the least recently used (read or written) goes first.

    Every method holds a lock, so several threads may share one cache.
    :meth:`get_or_create` builds a missing value once per key even when threads ask for it
    together (the others wait for that build); a factory that raises stores nothing.
    """

    def __init__(self, maxsize: int) -> None:
        if maxsize < 1:
            raise ValueError(f"maxsize must be at least 1, got {maxsize}")
        self.maxsize = maxsize
        self._data: OrderedDict[K, V] = OrderedDict()
        self._lock = threading.Lock()
        self._building: dict[K, _Build] = {}

    # ------------------------------------------------------------ with self._lock held
    def _get(self, key: K) -> V:
        value = self._data[key]
        self._data.move_to_end(key)
        return value

    def _set(self, key: K, value: V) -> None:
        self._data[key] = value
        self._data.move_to_end(key)
        while len(self._data) > self.maxsize:
            self._data.popitem(last=False)

    # ------------------------------------------------------------ the mapping
    def __getitem__(self, key: K) -> V:
        with self._lock:
            return self._get(key)

    def __setitem__(self, key: K, value: V) -> None:
        with self._lock:
            self._set(key, value)

    def __delitem__(self, key: K) -> None:
        with self._lock:
            del self._data[key]

    def __iter__(self) -> Iterator[K]:
        with self._lock:
            return iter(list(self._data))

    def __len__(self) -> int:
        with self._lock:
            return len(self._data)

    def clear(self) -> None:
        with self._lock:
            self._data.clear()

    def get_or_create(self, key: K, factory: Callable[[], V]) -> V:
        """The value of ``key``, built by ``factory()`` (and kept) if missing.  The factory
        runs outside the cache's lock; it must not ask this cache for the same key."""
        with self._lock:
            try:
                return self._get(key)
            except KeyError:
                pass
            build = self._building.get(key)
            if build is None:
                build = self._building[key] = _Build()
            build.users += 1
        try:
            with build.lock:
                with self._lock:
                    try:
                        return self._get(key)      # built while this thread waited
                    except KeyError:
                        pass
                value = factory()
                with self._lock:
                    self._set(key, value)
                return value
        finally:
            with self._lock:
                build.users -= 1
                if build.users == 0:
                    del self._building[key]
