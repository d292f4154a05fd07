"""Up-front memory checks: a setting or an input that would need more memory than the machine
has is a typed error that says how much it would need, before anything is allocated (not a
MemoryError, or the OOM killer, minutes into a run)."""

from __future__ import annotations

import os

from .errors import MclError

# Share of the available memory one allocation plan may take (the rest: the interpreter, the
# map, numba, the other buffers of a run, the other programs on the machine).
USABLE_SHARE = 0.8


def available_bytes() -> int | None:
    """Memory available to a new allocation (Linux MemAvailable, else free physical pages);
    None when the platform does not say."""
    try:
        with open("/proc/meminfo", "rb") as fh:
            for line in fh:
                if line.startswith(b"MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return None


def human(nbytes: float) -> str:
    for unit, size in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if nbytes >= size:
            return f"{nbytes / size:.1f} {unit}"
    return f"{int(nbytes)} B"


def check_fits(nbytes: float, what: str, error: type[MclError] = MclError,
               available: int | None = None) -> None:
    """Raise ``error`` when ``nbytes`` exceed USABLE_SHARE of the available memory."""
    avail = available_bytes() if available is None else available
    if avail is None:
        return
    if nbytes > USABLE_SHARE * avail:
        raise error(f"{what} needs about {human(nbytes)} of memory; {human(avail)} is "
                    f"available, of which {USABLE_SHARE:.0%} ({human(USABLE_SHARE * avail)}) "
                    f"may be planned")
