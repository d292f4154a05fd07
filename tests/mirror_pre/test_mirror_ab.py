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
        for f in ("trajectory.tum", "summary.json", "config.yaml", "trajectory.png",
                  "run.mcap"):  # run.mcap: each arm for Foxglove, as mcl localize writes it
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


def test_ab_report_html_in_chromium(ab_out, tmp_path):
    """report.html (mcl.reports.ab): self-contained; in headless Chromium (skipped without
    it, tests/browser_check.py) no console error or request, readable at 390 and 1280 px;
    the scan scrubber draws the chosen scan, with the folded beams of the mirror."""
    import re

    from browser_check import browser_or_skip, check_page, self_contained

    _, out = ab_out
    text = self_contained(out / "report.html")
    data = json.loads(re.search(r'id="scan-data">(.*?)</script>', text, re.S).group(1)
                      .replace("<\\/", "</"))
    assert len(data["scans"]) >= 100 and len(data["bearings"]) == len(data["scans"][0]["r"])
    assert max(len(s["f"]) for s in data["scans"]) > 10 and len(data["mirrors"]) >= 1
    assert 'id="metrics"' in text and 'id="mirror-table"' in text and 'id="errors"' in text
    b = browser_or_skip(tmp_path / "chromium")
    try:
        page = check_page(b, out / "report.html", "ab", tmp_path)
        dom = page.dom()
        for key in ('id="scan-canvas"', 'id="scan-slider"', 'id="scan-info"'):
            assert key in dom, key
        n = len(data["scans"])
        seen = []
        for k in (0, n // 2, n - 1):  # the slider scrubs: the readout and the canvas follow
            r = page.eval(f"""(() => {{ const s = document.getElementById('scan-slider');
                s.value = '{k}'; s.dispatchEvent(new Event('input'));
                const c = document.getElementById('scan-canvas');
                const px = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
                let ink = 0;
                for (let i = 0; i < px.length; i += 4) ink += px[i] < 120 || px[i + 2] < 120;
                return [c.dataset.scan, c.dataset.rawDrawn,
                        document.getElementById('scan-info').textContent, ink]; }})()""")
            assert r[0] == str(k) and int(r[1]) > 20, r
            assert r[2].startswith(f"scan {k + 1} / {n}"), r[2]
            assert r[3] > 300, r
            seen.append(r[2])
        assert len(set(seen)) == 3
        folded = page.eval("(() => { document.getElementById('scan-best').click(); return "
                           "Number(document.getElementById('scan-canvas').dataset.folded) })()")
        assert folded == max(len(s["f"]) for s in data["scans"])
        page.eval("(() => { const f = document.getElementById('follow'); f.checked = true;"
                  " f.dispatchEvent(new Event('change')); return 1; })()")
        page.collect()
        assert page.console_errors == []
    finally:
        b.close()
