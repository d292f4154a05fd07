"""``mcl diagnose REAL --sim SIM``: our simulator stands in for the user's. "Your simulator"
is the control corridor's floor plan rendered with another seed (mirror a wall, no people,
the published mount, no sensor effects, nominal noise: ``case("control", 5)``); "the real
world" is the same scene and route with one concealed effect (the recordings of
tests/diagnosis/conftest.py, whose own diagnoses are reused: ``fits=``). Each effect is found
relative to the simulator with the tolerances of test_diagnosis_recovery.py and
test_diagnosis_specular.py; identical pairs give no finding; a simulator noisier than the
real sensor says so; bad input fails with one typed line. (The pairs of surfaces, clutter and
noise: test_diagnosis_against_surfaces.py.)"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml

from mcl.diagnosis.pairing import match_bearings, pair_scans
from mcl.diagnosis.residuals import make_observations
from mcl.errors import RecordingError, TrajectoryError
from mcl.io.tum import read_tum, write_tum
from mcl.jobs.diagnose_sim import diagnose_sim
from mcl.types import OdomSample

REPO = Path(__file__).resolve().parents[2]
MAP = REPO / "maps" / "control.yaml"


def against(real: dict, sim: dict, out: Path, **kw) -> dict:
    """diagnose_sim of two fixture recordings, reusing their own diagnoses."""
    kw.setdefault("fits", (real["doc"], sim["doc"]))
    return diagnose_sim(real["sim"] / "recording", MAP, out, sim["sim"] / "recording",
                        poses=real["sim"] / "truth.tum", sim_poses=sim["sim"] / "truth.tum",
                        **kw)


def by_effect(doc: dict) -> dict:
    return {f["effect"]: f for f in doc["findings"]}


@pytest.fixture(scope="module")
def yours(case):
    return case("control", 5)


def test_identical_pair_no_finding(case, yours, tmp_path):
    """Same scene, no effect, same noise level (another seed), and the very same recording:
    no finding at all, not even noise."""
    for real, name in ((case("control"), "seeds"), (yours, "same")):
        doc = against(real, yours, tmp_path / name)
        assert doc["findings"] == [], doc["findings"]
        assert doc["against"] == "recording"
        assert {m["effect"] for m in doc["matched"]} >= {"noise"}
        imp = doc["improvement"]
        assert abs(imp["gain_per_beam"]) < 1e-9
        assert doc["pairing"]["mode"] == "stamp" and doc["pairing"]["dropped"] == 0
        prof = yaml.safe_load((tmp_path / name / "profile.yaml").read_text())
        assert prof["effects"] == {}
    assert "Nothing" in (tmp_path / "seeds" / "report.md").read_text()


@pytest.mark.parametrize("name", ["latency", "range_bias", "mount_offset", "raydrop"])
def test_effect_missing_from_simulator(case, yours, tmp_path, name):
    doc = against(case(name), yours, tmp_path)
    f = by_effect(doc)
    assert name in f and f[name]["relation"] == "missing"
    p = f[name]["parameters"]
    if name == "latency":
        assert abs(p["delay_s"] - 0.03) < 0.005
        assert "latency" in f[name]["explanation"] and " ms " in f[name]["explanation"]
        assert set(f) == {"latency"}
    elif name == "range_bias":
        assert abs(p["offset_m"] - 0.03) < 0.01 and abs(p["scale"] - 1.008) < 0.003
        assert f["noise"]["relation"] == "missing"
        assert abs(f["noise"]["parameters"]["sigma_m"] - 0.03) < 0.005
        assert "latency" not in f
    elif name == "mount_offset":
        assert abs(p["x_m"] - 0.04) < 0.02 and abs(p["y_m"] + 0.03) < 0.02
        assert abs(math.degrees(p["yaw_rad"] - 0.02)) < 0.3
    else:
        assert abs(p["incidence_deg"] - 60.0) < 3.0
    imp = doc["improvement"]
    # held out, beam by beam: the simulator's scans with the finding applied are closer
    assert imp["after"]["loglik_per_beam"] > imp["before"]["loglik_per_beam"]
    if name != "raydrop":  # drops move no range
        assert imp["after"]["residual_rmse_m"] < imp["before"]["residual_rmse_m"]
    assert all(k["loglik_after"] > k["loglik_before"] for k in imp["per_fold"])
    out = json.loads((tmp_path / "diagnosis.json").read_text())
    assert out["against"] == "recording" and set(out["sim_fit"]) >= {"before", "after"}
    assert set(out["fit"]) == {"before", "after"}
    prof = yaml.safe_load((tmp_path / "profile.yaml").read_text())
    assert name in prof["effects"]
    assert (tmp_path / "sim_fit.png").is_file()


def test_motion_distortion_missing_from_simulator(case, tmp_path, scenes):
    """The real scanner sweeps its beams over 100 ms (stamped at the first); your simulator
    takes each scan at one instant: the sweep is missing, within the tolerance of the
    concealed-effect test (conftest SWEEP_TOL_S), and replaying it brings the simulator's
    scans closer to the real ones held out. Your simulator with the same sweep (another
    seed): present in both, no finding. Both on the turn route (conftest TURN_ROUTE)."""
    real = case("motion_distortion")
    doc = against(real, case("turn_control", 5), tmp_path / "missing")
    f = by_effect(doc)
    assert set(f) == {"motion_distortion"}, doc["findings"]
    md = f["motion_distortion"]
    assert md["relation"] == "missing"
    assert abs(md["parameters"]["scan_time_s"] - 0.1) < scenes.sweep_tol_s
    assert md["parameters"]["stamp_beam"] == "first"
    assert "sweeps over 100 ms" in md["explanation"] and "first beam" in md["explanation"]
    imp = doc["improvement"]
    assert imp["after"]["loglik_per_beam"] > imp["before"]["loglik_per_beam"] + 0.1
    assert imp["after"]["residual_rmse_m"] < 0.7 * imp["before"]["residual_rmse_m"]
    assert all(k["loglik_after"] > k["loglik_before"] for k in imp["per_fold"])
    prof = yaml.safe_load((tmp_path / "missing" / "profile.yaml").read_text())
    sec = prof["effects"]["motion_distortion"]
    assert abs(sec["scan_time_s"] - 0.1) < scenes.sweep_tol_s and sec["stamp_beam"] == "first"
    both = against(real, case("motion_distortion", 5), tmp_path / "both")
    assert both["findings"] == [], both["findings"]
    assert {m["effect"] for m in both["matched"]} >= {"motion_distortion", "noise"}
    assert abs(both["improvement"]["gain_per_beam"]) < 1e-9


def test_pose_pairing_when_stamps_differ(case, yours, tmp_path):
    """The simulator's run stamped on another clock: paired by nearest pose, pose gaps
    recorded; the finding is the same."""
    from mcl.io import open_recording, write_rosbag

    with open_recording(yours["sim"] / "recording") as rec:
        frames = list(rec.frames())
        mount = rec.laser_mount
    shift = 5000.0
    scans = [replace(fr.scan, stamp=fr.scan.stamp + shift) for fr in frames]
    odom = [OdomSample(fr.scan.stamp + shift, fr.odom) for fr in frames if fr.odom]
    bag = write_rosbag(tmp_path / "shifted", scans, odom, mount, fmt="mcap")
    ref = read_tum(yours["sim"] / "truth.tum")
    write_tum(tmp_path / "shifted.tum", ref.stamps + shift, ref.poses)
    real = case("latency")
    doc = diagnose_sim(real["sim"] / "recording", MAP, tmp_path / "o", bag,
                       poses=real["sim"] / "truth.tum", sim_poses=tmp_path / "shifted.tum",
                       fits=(real["doc"], yours["doc"]))
    assert doc["pairing"]["mode"] == "pose"
    # the real scans are stamped 30 ms late: their poses are 30 ms of motion ahead
    assert doc["pairing"]["gap_m_median"] < 0.03
    assert len(doc["pairing"]["per_pair"]) == doc["pairing"]["pairs"]
    assert any("do not overlap" in n for n in doc["notes"])
    assert set(by_effect(doc)) == {"latency"}
    with pytest.raises(TrajectoryError, match="overlap in time"):
        diagnose_sim(real["sim"] / "recording", MAP, tmp_path / "o2", bag,
                     poses=real["sim"] / "truth.tum", sim_poses=tmp_path / "shifted.tum",
                     pair="stamp", fits=(real["doc"], yours["doc"]))


def test_bad_input(case, yours, tmp_path):
    real = case("control")
    with pytest.raises(TrajectoryError, match="--sim-poses"):
        diagnose_sim(real["sim"] / "recording", MAP, tmp_path / "a", yours["sim"] / "recording",
                     poses=real["sim"] / "truth.tum")
    # not overlapping in space: the simulator drove 50 m away
    ref = read_tum(yours["sim"] / "truth.tum")
    far = tmp_path / "far.tum"
    write_tum(far, ref.stamps, ref.poses + np.array([50.0, 0.0, 0.0]))
    p = subprocess.run([sys.executable, "-m", "mcl.cli", "diagnose",
                        str(real["sim"] / "recording"), "--map", str(MAP),
                        "--poses", str(real["sim"] / "truth.tum"),
                        "--sim", str(yours["sim"] / "recording"), "--sim-poses", str(far),
                        "--out", str(tmp_path / "o"), "--quiet"],
                       capture_output=True, text=True)
    assert p.returncode == 2, p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and "overlap in space" in p.stderr
    p = subprocess.run([sys.executable, "-m", "mcl.cli", "diagnose",
                        str(real["sim"] / "recording"), "--map", str(MAP),
                        "--poses", str(real["sim"] / "truth.tum"),
                        "--sim", str(yours["sim"] / "recording"),
                        "--out", str(tmp_path / "o"), "--quiet"],
                       capture_output=True, text=True)
    assert p.returncode == 2 and "--sim-poses" in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1


def test_scanners_resampled_or_refused():
    b = np.linspace(-math.pi, math.pi, 360, endpoint=False)
    same = match_bearings(b, b)
    assert not same.resampled and same.valid.all()
    half = match_bearings(b, b[::2])  # 180 beams over the same field of view
    assert half.resampled and half.valid.all() and "resampled" in half.note
    assert np.abs(b[::2][half.sim_index] - b).max() <= (b[1] - b[0]) + 1e-9
    with pytest.raises(RecordingError, match="common field of view"):
        match_bearings(b, np.linspace(-0.5, 0.5, 120))  # a 57 deg scanner
    with pytest.raises(RecordingError, match="too coarse"):
        match_bearings(b, b[::10])


def test_pairing_by_stamp_and_pose():
    t = np.arange(50) * 0.1
    poses = np.column_stack([0.05 * np.arange(50), np.zeros(50), np.zeros(50)])
    z = np.ones((50, 4))
    bear = np.linspace(-1, 1, 4)

    def obs(tt, pp):
        return make_observations(tt, z, bear, (0, 0, 0), 0.1, 10.0, tt, pp)

    p = pair_scans(obs(t, poses), obs(t + 0.02, poses))
    assert p.mode == "stamp" and p.real.size == 50 and np.array_equal(p.sim, np.arange(50))
    p = pair_scans(obs(t, poses), obs(t + 100.0, poses + [0.01, 0, 0]))
    assert p.mode == "pose" and np.allclose(p.gap_m, 0.01)
    # half the simulator's route far off: those real scans are dropped and counted
    far = poses.copy()
    far[25:, 1] += 1.0
    p = pair_scans(obs(t, poses), obs(t + 100.0, far), "pose")
    assert p.dropped > 0 and p.real.size + p.dropped == 50 and p.gap_m.max() <= 0.1
    with pytest.raises(TrajectoryError, match="overlap in time"):
        pair_scans(obs(t, poses), obs(t + 100.0, poses), "stamp")


def _doc(findings, sigma=0.0105, rejected=()):
    fs = [{"effect": n, "parameters": p, "uncertainty": u, "where": {},
           "heldout_gain_per_beam": 0.1} for n, p, u in findings]
    return {"findings": fs, "rejected": [{"effect": n, "parameters": p} for n, p in rejected],
            "fit": {"after": {"sigma_m": sigma}}, "poses_source": "reference x"}


def test_compare_fits_effect_by_effect():
    """Present in both alike: no finding; both, by different amounts: the difference to add;
    the simulator only: reported as such; segments matched by place."""
    from mcl.diagnosis.against import compare_fits

    lat = lambda d: ("latency", {"delay_s": d}, {"delay_s": 0.0005})  # noqa: E731
    mir = ("mirror", {"segments": [[7.0, 2.4, 8.5, 2.4]]}, {})
    c = compare_fits(_doc([lat(0.030), mir]), _doc([lat(0.0305), mir]))
    assert c.findings == [] and {m["effect"] for m in c.matched} == {"latency", "mirror",
                                                                      "noise"}
    c = compare_fits(_doc([lat(0.030)]), _doc([lat(0.010)]))
    (f,) = c.findings
    assert f["relation"] == "differs" and abs(f["parameters"]["delay_s"] - 0.020) < 1e-9
    c = compare_fits(_doc([]), _doc([lat(0.020)]))
    (f,) = c.findings
    assert f["relation"] == "simulator_only" and "lacks it" in __import__(
        "mcl.diagnosis.against_report", fromlist=["x"]).sentence(f)
    # accepted on one side, the other side's rejected fit agrees: present in both
    c = compare_fits(_doc([lat(0.004)]), _doc([], rejected=[("latency", {"delay_s": 0.0035})]))
    assert c.findings == []
    # a mirror elsewhere is the simulator's own
    c = compare_fits(_doc([mir]), _doc([("mirror", {"segments": [[1.0, 0.0, 2.0, 0.0]]}, {})]))
    assert {(f["effect"], f["relation"]) for f in c.findings} == {("mirror", "missing"),
                                                                  ("mirror", "simulator_only")}
