"""Sim-vs-real diagnosis: compare real scans with scans simulated in the map at the same poses,
locate where they disagree, explain the mismatch with parametric effects of the simulator
(:mod:`mcl.simulate` effect names and parameters), fit them with block cross-validation and
write a replayable effects profile.

Layers: :mod:`.residuals` (ray casting on the map grid, per-beam table), :mod:`.effects`
(candidate effects and their fits), :mod:`.fit` (likelihood, cross-validation, greedy
selection), :mod:`.specular` (mirror and glass segments the map lacks), :mod:`.locate`
(where the mismatch concentrates), :mod:`.report` (JSON, Markdown, figures, profile),
:mod:`.job` (the I/O-level job behind ``mcl diagnose``).
"""

from __future__ import annotations

__all__ = ["diagnose", "diagnose_arrays"]


def __getattr__(name):
    if name == "diagnose":
        from .job import diagnose

        return diagnose
    if name == "diagnose_arrays":
        from .job import diagnose_arrays

        return diagnose_arrays
    raise AttributeError(name)
