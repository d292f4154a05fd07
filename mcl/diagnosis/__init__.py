"""Sim-vs-real diagnosis: compare real scans with scans simulated in the map at the same poses,
locate where they disagree, explain the mismatch with parametric effects of the simulator
(:mod:`mcl.sim` effect names and parameters), fit them with block cross-validation and write
a replayable effects profile.

Layers, each importing only those above it in this list:

- :mod:`.residuals`: ray casting on the map grid, the observations, the simulated scans and
  the per-beam table; :mod:`.segments`: mirror / glass segments cast over the grid;
- :mod:`.model`: the shared model: likelihood, fits of the model's geometry and spread,
  candidates, the acceptance rule, the jackknife;
- the effect families, one object each (fit, explain, profile, significance):
  :mod:`.geometric`, :mod:`.specular` (package: propose, segment_fit, select),
  :mod:`.clutter` (package: mixed_pixels, unmapped), :mod:`.noise`, :mod:`.raydrop`;
- :mod:`.effects`: the registry, effect name -> family;
- :mod:`.locate` (where the mismatch concentrates), :mod:`.report` (JSON entries, report.md,
  profile.yaml) and :mod:`.figures` (every figure);
- :mod:`.selection`: the greedy selection over the families and :func:`diagnose_arrays`.

The job with files behind ``mcl diagnose`` is :func:`mcl.jobs.diagnose.diagnose`.
"""

from __future__ import annotations

from .selection import diagnose_arrays, select

__all__ = ["diagnose_arrays", "select"]
