"""The factorisation cache: by ``(form, shift)``, the least recently used evicted beyond a memory budget."""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, field

__all__ = ["FactorCache", "CacheStats"]


@dataclass
class CacheStats:
    """Counters of an operator's factorisations and solves (``as_dict()`` goes into the histories).

    Example
    -------
    >>> CacheStats(misses=3).as_dict()["factorizations"]
    3
    """

    hits: int = 0
    misses: int = 0
    evictions: int = 0
    factor_seconds: float = 0.0
    solve_seconds: float = 0.0
    solves: int = 0
    solve_calls: int = 0
    peak_bytes: int = 0
    analyses: int = 0
    unrefined_columns: int = 0
    own_analysis_refactorizations: int = 0
    superlu_fallbacks: int = 0
    worst_unrefined_residual: float = 0.0
    smw_refinements: int = 0
    derived_residuals: int = 0  # SMW solves whose first residual check needed no product with F
    derived_rejected: int = 0  # ... of which the rounding bound did not settle it (multiplied after all)
    shift_errors: int = 0
    shifts: list = field(default_factory=list)

    def as_dict(self) -> dict:
        return {
            "hits": self.hits,
            "misses": self.misses,
            "factorizations": self.misses,
            "evictions": self.evictions,
            "factor_seconds": self.factor_seconds,
            "solve_seconds": self.solve_seconds,
            "solved_columns": self.solves,
            "solve_calls": self.solve_calls,
            "peak_cache_bytes": self.peak_bytes,
            "pardiso_analyses": self.analyses,
            "unrefined_columns": self.unrefined_columns,
            "own_analysis_refactorizations": self.own_analysis_refactorizations,
            "superlu_fallbacks": self.superlu_fallbacks,
            "worst_unrefined_residual": self.worst_unrefined_residual,
            "smw_refinements": self.smw_refinements,
            "derived_residuals": self.derived_residuals,
            "derived_rejected": self.derived_rejected,
            "shift_errors": self.shift_errors,
        }


class FactorCache:
    """Factorisations by key, in the order of their last use; beyond the budget the least recently used go.

    One factorisation always stays (the one just made).  ``shared_bytes()`` is what the
    factorisations hold besides their own bytes (shared analyses), and ``on_discard(key)`` is
    told of every factorisation that goes, so that data built on it (SMW factors) goes too.

    Parameters
    ----------
    memory_budget : int
        Bytes the factorisations may hold together.
    stats : CacheStats
        The operator's counters (hits, evictions, peak bytes).
    shared_bytes : callable, optional
        Bytes held besides the factorisations' own.
    on_discard : callable, optional
        Called with the key of a factorisation that is released.

    Example
    -------
    >>> class Fac:
    ...     nbytes = 10
    ...     def release(self):
    ...         pass
    >>> cache = FactorCache(25, CacheStats())
    >>> for q in (1.0, 2.0, 3.0):
    ...     cache.put(("T", q), Fac())
    >>> list(cache), cache.stats.evictions
    ([('T', 2.0), ('T', 3.0)], 1)
    """

    def __init__(self, memory_budget: int, stats: CacheStats, *, shared_bytes=lambda: 0, on_discard=lambda key: None):
        self.memory_budget = int(memory_budget)
        self.stats = stats
        self._shared_bytes, self._on_discard = shared_bytes, on_discard
        self._entries: OrderedDict = OrderedDict()

    def __contains__(self, key) -> bool:
        return key in self._entries

    def __iter__(self):
        return iter(self._entries)

    def __len__(self) -> int:
        return len(self._entries)

    def values(self):
        """The cached factorisations, least recently used first."""
        return self._entries.values()

    @property
    def cached_bytes(self) -> int:
        """Bytes held by the cached factorisations and what they share."""
        return sum(f.nbytes for f in self._entries.values()) + self._shared_bytes()

    def hit(self, key):
        """The factorisation ``key`` marked as just used (a hit), or ``None`` (not cached)."""
        if key not in self._entries:
            return None
        self.stats.hits += 1
        self._entries.move_to_end(key)
        return self._entries[key]

    def put(self, key, factor) -> None:
        """Hold ``factor`` as the most recently used, replacing (and releasing) one held under ``key``."""
        old = self._entries.pop(key, None)
        if old is not None:
            old.release()
            self._on_discard(key)
        self._entries[key] = factor
        self._evict()
        self.stats.peak_bytes = max(self.stats.peak_bytes, self.cached_bytes)

    def seed(self, key, factor) -> None:
        """Hold a factorisation made elsewhere (the mass matrix's), without counting or evicting."""
        self._entries[key] = factor

    def discard(self, key) -> None:
        """Release the factorisation ``key`` now (no-op if none is cached)."""
        if key in self._entries:
            self._entries.pop(key).release()
            self._on_discard(key)

    def prefer(self, keys) -> None:
        """Mark the cached ones of ``keys`` as the most recently used, in that order."""
        for key in keys:
            if key in self._entries:
                self._entries.move_to_end(key)

    def clear(self) -> None:
        """Release every factorisation."""
        for key in list(self._entries):
            self.discard(key)

    def _evict(self) -> None:
        while len(self._entries) > 1 and self.cached_bytes > self.memory_budget:
            self.discard(next(iter(self._entries)))  # least recently used first
            self.stats.evictions += 1
