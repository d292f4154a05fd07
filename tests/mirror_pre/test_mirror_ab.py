"""``mcl localize`` with the stage (DIR/mirrors.json) and the ``mcl ab`` job."""

from __future__ import annotations

import json

import numpy as np
import pytest


def test_localize_writes_the_tracked_mirrors(corridor_localized):
    out, res = corridor_localized
    s = res.summary
    assert s["preprocessing"] == "mirror"
    assert s["mirror_beam_share"] > 0.01
    assert s["mirror"]["n_confirmed"] == 1
    mirrors = json.loads((out / "mirrors.json").read_text())
    assert len(mirrors) >= 1
    m = [m for m in mirrors if m["confirmed"]][0]
    for key in ("p1", "p2", "alpha", "rho", "cov", "confirmed", "n_scans"):
        assert key in m
    assert len(m["p1"]) == 2 and np.asarray(m["cov"]).shape == (2, 2)
    assert isinstance(m["n_scans"], int) and m["n_scans"] > 20
    xs = sorted([m["p1"][0], m["p2"][0]])
    assert xs == pytest.approx([10.0, 11.8], abs=0.1)


@pytest.fixture(scope="module")
def ab_out(cli, corridor_bag, tmp_path_factory):
    out = tmp_path_factory.mktemp("ab") / "out"
    p = cli(["ab", corridor_bag.recording, "--map", corridor_bag.map_yaml, "--gt",
             corridor_bag.truth_tum, "--initial-pose", corridor_bag.initial_pose_arg, "--out",
             out])
    return p, out


def test_ab_cli_writes_both_runs_and_the_comparison(ab_out):
    p, out = ab_out
    assert p.returncode == 0, p.stderr
    assert "with mirror" in p.stdout and "without mirror" in p.stdout
    for name in ("with_mirror", "without_mirror"):
        d = out / name
        for f in ("trajectory.tum", "summary.json", "config.yaml", "trajectory.png"):
            assert (d / f).is_file(), (name, f)
    assert (out / "with_mirror" / "mirrors.json").is_file()
    assert not (out / "without_mirror" / "mirrors.json").exists()
    # the same config and seed in both
    assert (out / "with_mirror" / "config.yaml").read_text() == \
        (out / "without_mirror" / "config.yaml").read_text()
    ab = json.loads((out / "ab.json").read_text())
    for name in ("with_mirror", "without_mirror"):
        for k in ("ate_m", "ate_deg", "fail_share", "update_ms_median", "mirror_beam_share"):
            assert ab[name][k] is not None, (name, k)
    assert ab["with_mirror"]["mirror_beam_share"] > 0.01
    assert ab["without_mirror"]["mirror_beam_share"] == 0.0
    assert ab["with_mirror"]["fail_share"] == 0.0
    assert ab["with_mirror"]["ate_m"] < 0.05 and ab["without_mirror"]["ate_m"] < 0.05
    assert ab["difference"]["trajectory_distance_mean_m"] < 0.05


def test_ab_report_shows_the_figures(ab_out):
    _, out = ab_out
    report = (out / "report.md").read_text()
    for fig in ("mirrors_map.png", "mirror_scan.png", "errors.png"):
        assert f"({fig})" in report
        assert (out / fig).stat().st_size > 10_000
    assert "| ATE [m] |" in report and "with mirror stage" in report


def test_ab_bad_mirror_section_is_a_config_error(cli, corridor_bag, tmp_path):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("mirror:\n  tua: 0.5\n")
    p = cli(["ab", corridor_bag.recording, "--map", corridor_bag.map_yaml, "--config", cfg,
             "--out", tmp_path / "o"])
    assert p.returncode == 2
    assert "tua" in p.stderr and "valid:" in p.stderr


def test_ab_library_one_worker(corridor_bag, tmp_path):
    """run_ab without parallel processes gives the same numbers as with them."""
    from mcl.jobs.ab import run_ab

    doc = run_ab(corridor_bag.recording, corridor_bag.map_yaml, tmp_path / "o",
                 gt=corridor_bag.truth_tum, initial_pose=corridor_bag.info["initial_pose"],
                 workers=1)
    assert doc["with_mirror"]["ate_m"] == pytest.approx(
        json.loads((tmp_path / "o" / "ab.json").read_text())["with_mirror"]["ate_m"])
    assert doc["with_mirror"]["mirrors_confirmed"] == 1
