"""The machine's memory as the kernel reports it: the default factor-cache budget, the guards of growing factors."""

from __future__ import annotations

__all__ = ["available_memory", "default_memory_budget"]


def _meminfo(field: str) -> int:
    """A ``/proc/meminfo`` field in bytes; 8 GiB where it cannot be read."""
    try:
        with open("/proc/meminfo") as fh:
            info = {line.split(":")[0]: int(line.split()[1]) * 1024 for line in fh}
        return int(info.get(field, 8 * 2**30))
    except OSError:
        return 8 * 2**30


def available_memory() -> int:
    """Bytes the kernel reports as available (``MemAvailable``); 8 GiB where it cannot be read.

    Example
    -------
    >>> available_memory() > 0
    True
    """
    return _meminfo("MemAvailable")


def default_memory_budget() -> int:
    """Default factor-cache budget: a quarter of the machine's memory, at most 6 GiB and a third of the free memory.

    The machine's memory sets it, not what happens to be free: the budget decides how many shifts
    fit the cache and how the eigenvalue searches group their poles, so a budget that followed
    the other processes would change a run's path from one run to the next.  Only where less
    than three quarters of the machine's memory is free does the third of the free memory
    decide.  The rest is left for the low-rank factors and for factorisations being computed.

    Example
    -------
    >>> 0 < default_memory_budget() <= 6 * 2**30
    True
    """
    return int(min(0.25 * _meminfo("MemTotal"), available_memory() / 3, 6 * 2**30))
