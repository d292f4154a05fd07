"""run.rrd (mcl.io.rerun_run, ``mcl localize --viz rerun``): a clear one-line error without
rerun-sdk; with it, the frames read back from the file (entities, rows per scan)."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from mcl.errors import ConfigError
from mcl.maps import OccupancyMap
from mcl.runview import FoldedBeams, MirrorView, RunFrame
from mcl.types import Estimate, Health, LaserMount, Pose2D, Scan

REPO = Path(__file__).resolve().parents[2]


def test_without_rerun_sdk_a_one_line_error(monkeypatch, capsys, tmp_path):
    from mcl.cli.main import main
    from mcl.io.rerun_run import require_rerun

    monkeypatch.setitem(sys.modules, "rerun", None)  # import rerun -> ImportError
    with pytest.raises(ConfigError, match="rerun-sdk"):
        require_rerun()
    rc = main(["localize", str(REPO / "data/radish/fr079.clf.bz2"), "--map",
               str(REPO / "maps/fr079.yaml"), "--out", str(tmp_path / "o"), "--viz", "rerun",
               "--quiet"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "\n" not in err and "pip install" in err
    assert not (tmp_path / "o" / "trajectory.tum").exists()  # failed before any work


def test_rerun_file_round_trip(tmp_path):
    pytest.importorskip("rerun", reason="rerun-sdk not installed (the 'rerun' extra)")
    import rerun_bindings as rb

    if not hasattr(rb, "RrdReaderInternal"):
        pytest.skip("this rerun-sdk has no RRD reader binding to read the file back")
    from mcl.io.rerun_run import RerunRunWriter

    path = tmp_path / "run.rrd"
    w = RerunRunWriter(path, reference=(np.array([1.0, 2.0]), np.array([[0, 0, 0], [1, 0, 0.]])))
    w.write_map(OccupancyMap(np.array([[0, 100], [-1, 0]], dtype=np.int8), 0.5, (1, -2, 0.1)),
                1.0)
    mir = [MirrorView(1, (0.0, 1.0), (2.0, 1.0), math.pi / 2, 1.0, np.eye(2) * 1e-4, True)]
    for i in range(3):
        h = Health("ok" if i < 2 else "lost", fit=0.8, ess=100.0, cluster_weight=0.9)
        est = Estimate(1.0 + i, Pose2D(i, 0.0, 0.1), np.eye(3) * 0.01, Pose2D(i, 0, 0),
                       np.eye(3), True, 100.0, 10, True, health=h)
        w.add(RunFrame(1.0 + i, est,
                       Scan(1.0 + i, np.array([1, 2, np.inf], np.float32), -0.1, 0.1, 0.05, 10),
                       Pose2D(0, 0, 0), LaserMount(), np.zeros((5, 3)),
                       FoldedBeams(np.ones((2, 2)), np.ones((1, 2)), (0.0, 0.0)), mir))
    w.close()
    rows: dict[str, int] = {}
    static = set()
    for c in rb.RrdReaderInternal(str(path)).stream().to_chunks():
        p = str(c.entity_path)
        rows[p] = rows.get(p, 0) + c.num_rows
        if c.is_static:
            static.add(p)
    for e in ("/world/robot", "/world/robot/laser/scan", "/world/pose_2sigma",
              "/world/particles", "/world/mirrors", "/world/mirrors/band_2sigma",
              "/world/robot/folded_before", "/health/fit"):
        assert rows.get(e) == 3, (e, rows.get(e))
    assert rows["/health/status"] == 2  # a line when the status changes
    assert {"/world/map", "/world/ground_truth"} <= static
