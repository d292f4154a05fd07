"""The real recordings the diagnosis benchmarks run on: name -> (recording, map, reference
poses or None). fr079 ships with the project; intel and the lab bag come from ../shared/data
(see its README for the licences)."""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data"

REAL_LOGS = {
    "fr079": (ROOT / "data/radish/fr079.clf.bz2", ROOT / "maps/fr079.yaml",
              ROOT / "data/radish/fr079_reference_poses.txt"),
    "intel": (SHARED / "radish/intel.clf.bz2", ROOT / "maps/intel.yaml",
              SHARED / "radish/intel_reference_poses.txt"),
    "lab": (SHARED / "quickmcl_lab/test_drive.bag", SHARED / "quickmcl_lab/lab.yaml", None),
}
#: the logs with reference poses (the injection benchmarks need them)
REFERENCED_LOGS = {k: v for k, v in REAL_LOGS.items() if v[2] is not None}
