"""Typed exceptions raised by the library. The CLI turns them into one line and exit code 2."""

from __future__ import annotations


class MclError(Exception):
    """Base class of every error the library raises on bad input."""


class ConfigError(MclError):
    """A configuration file or value is invalid (unknown key, bad type, out of range)."""


class MapError(MclError):
    """A map file is missing, malformed, or unusable (e.g. it has no free cell)."""


class ScanError(MclError):
    """A laser scan is malformed (bad angles, wrong dtype/shape, inconsistent beam count)."""


class PoseError(MclError):
    """A pose is unusable: not finite, outside the map, or in occupied space."""


class RecordingError(MclError):
    """A recording cannot be read: missing topics or transforms, truncated or corrupt data."""


class TrajectoryError(MclError):
    """A trajectory file is malformed or does not overlap the data it is compared with."""


class StateError(MclError):
    """The localizer was used out of order (e.g. an update before any initial pose)."""


class StageError(MclError):
    """A scan preprocessing stage is unavailable (its package fails to import) or does not
    implement the :class:`mcl.preprocess.ScanStage` protocol."""
