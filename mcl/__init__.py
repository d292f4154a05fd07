"""mcl: fast Monte Carlo localization for 2D lidars (numba), with mirror preprocessing.

Public API::

    from mcl import Localizer, Pose2D, Scan, LaserMount, load_map, load_config

Names are imported lazily (PEP 562) so that ``mcl --help`` does not load numba.
"""

from importlib import import_module
from pathlib import Path as _Path

from .jitcache import drop_stale as _drop_stale
from .jitcache import drop_stale_of as _drop_stale_of

__version__ = "0.1.0"

# numba caches of changed kernels (mcl.jitcache), ours and mirror_pre's (found, not imported:
# mirror_pre imports nothing of mcl)
_drop_stale(_Path(__file__).parent)
_drop_stale_of("mirror_pre")

_EXPORTS = {
    "Config": "config", "load_config": "config", "Localizer": "localizer",
    "OccupancyMap": "maps", "load_map": "maps", "Estimate": "types", "LaserMount": "types",
    "OdomSample": "types", "Pose2D": "types", "Scan": "types", "MclError": "errors",
    "ConfigError": "errors", "MapError": "errors", "PoseError": "errors",
    "RecordingError": "errors", "ScanError": "errors", "StateError": "errors",
    "TrajectoryError": "errors",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(import_module(f".{_EXPORTS[name]}", __name__), name)
    raise AttributeError(f"module 'mcl' has no attribute {name!r}")
