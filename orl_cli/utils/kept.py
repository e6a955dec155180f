"""Per-process caches of the last few results, by a key that holds what decides them."""

from __future__ import annotations

from collections import OrderedDict


def kept(cache: OrderedDict, key, build, limit: int):
    """``cache[key]``, built by ``build()`` the first time; the last ``limit`` kept."""
    if key in cache:
        cache.move_to_end(key)
        return cache[key]
    value = cache[key] = build()
    while len(cache) > limit:
        cache.popitem(last=False)
    return value
