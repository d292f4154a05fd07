"""The ``report.html`` of ``mcl ab``, ``mcl diagnose`` and ``mcl batch`` in a real browser.

Small runs made once for the module: a short drive past the mirror of the corridor_mirror scene
(about 17 s of scans), run through ``run_ab`` (one process, few particles), diagnosed against
the control map (the same corridor with a wall where the mirror is: the diagnosis finds the
mirror) with ``--poses truth.tum``, and five batch cells (two configs x two seeds of
``localize``, and a corrupt recording that fails) with their report.

Each page is checked as a file (self-contained: no http(s) URL, no external script, style or
image) and in headless Chromium, driven over the DevTools protocol on a pipe
(tests/browser_check.py): no console error or uncaught exception, no request leaving the file,
screenshots at 390 px (a phone) and 1280 px (a laptop) that are not blank and do not scroll
sideways, the key elements in the DOM (the scrubber, the sortable table, each finding), the
scrubber's slider and the table's sort working. Without Chromium the browser tests skip
(``.ci/run`` installs Debian's ``chromium``). ``MCL_REPORT_SHOTS=DIR`` keeps the screenshots.
"""

from __future__ import annotations

import os
import re
import shutil
from pathlib import Path
from types import SimpleNamespace

import pytest
import yaml
from browser_check import Browser, chromium, image_stats

REPO = Path(__file__).resolve().parents[1]
SCENE = REPO / "configs" / "scenes" / "corridor_mirror.yaml"
MIRROR_MAP = REPO / "maps" / "corridor_mirror.yaml"
CONTROL_MAP = REPO / "maps" / "control.yaml"
ROUTE = [[6.0, 1.2], [13.5, 1.2]]  # past the mirror (x 10 .. 11.8 on the upper wall)
FAST = {"particle_filter": {"min_particles": 100, "max_particles": 300},
        "laser": {"max_beams": 60}}
WIDTHS = (390, 1280)


# ------------------------------------------------------------------------------ the runs


@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    from mcl.jobs.simulate import simulate

    d = tmp_path_factory.mktemp("reports_drive")
    doc = yaml.safe_load(SCENE.read_text())
    doc["map"] = str(MIRROR_MAP)
    doc["route"]["waypoints"] = ROUTE
    (d / "scene.yaml").write_text(yaml.safe_dump(doc))
    info = simulate(d / "scene.yaml", d / "sim", effects={"effects": {"noise": {"sigma_m": 0.02}}})
    return SimpleNamespace(dir=d, recording=Path(info["recording"]), truth=d / "sim" / "truth.tum",
                           initial_pose=info["initial_pose"])


@pytest.fixture(scope="module")
def ab_report(drive):
    from mcl.config import Config
    from mcl.jobs.ab import run_ab

    out = drive.dir / "ab"
    ab = run_ab(drive.recording, MIRROR_MAP, out, gt=drive.truth, initial_pose=drive.initial_pose,
                config=Config().replace(**FAST), workers=1)
    return SimpleNamespace(out=out, html=out / "report.html", ab=ab)


@pytest.fixture(scope="module")
def diag_report(drive):
    from mcl.jobs.diagnose import diagnose

    out = drive.dir / "diag"
    doc = diagnose(drive.recording, CONTROL_MAP, out, poses=drive.truth)
    return SimpleNamespace(out=out, html=out / "report.html", doc=doc)


@pytest.fixture(scope="module")
def batch_report(drive):
    from mcl.batch.cells import expand
    from mcl.batch.manifest import parse_manifest
    from mcl.batch.report import write_report
    from mcl.jobs.batch import run_cell

    d = drive.dir / "batch"
    d.mkdir()
    (d / "broken.bag").write_bytes(b"#ROSBAG V2.0\n" + bytes(range(256)))
    man = {"runs": [{"name": "corridor", "recording": str(drive.recording),
                     "map": str(MIRROR_MAP), "gt": str(drive.truth),
                     "initial_pose": list(drive.initial_pose)},
                    {"recording": "broken.bag", "map": str(MIRROR_MAP)}],
           "configs": {"fast": FAST, "fewer": {**FAST, "laser": {"max_beams": 30}}},
           "seeds": [0, 1], "jobs": ["localize"]}
    m = parse_manifest(man, d / "m.yaml")
    rows = []
    for cell in expand(m):
        row = run_cell(cell.payload(d))
        rows.append({**row, "name": cell.run.name, "config": cell.config.name,
                     "seed": cell.seed, "job": cell.job})
    write_report(d, rows, m, SimpleNamespace(n_skipped=0, workers=0, notes=[]))
    return SimpleNamespace(out=d, html=d / "report.html", rows=rows)


# ------------------------------------------------------------------------------ as files

URL = re.compile(r"https?://", re.I)


def _self_contained(path: Path) -> str:
    text = path.read_text(encoding="utf-8")
    assert text.startswith("<!DOCTYPE html>")
    assert not URL.search(text), URL.search(text)
    assert not re.search(r"<(link|iframe|object|embed)\b", text, re.I)
    assert not re.search(r"<script[^>]*\bsrc=", text, re.I)
    for m in re.finditer(r"\b(?:src|href)\s*=\s*\"([^\"]*)\"", text):
        assert m.group(1).startswith(("data:", "#")), m.group(1)[:80]
    assert "url(" not in text and "@import" not in text
    assert 'name="viewport"' in text
    return text


def test_ab_report_file(ab_report):
    text = _self_contained(ab_report.html)
    assert (ab_report.out / "report.md").is_file()  # kept
    for key in ("id=\"scrubber\"", "id=\"scan-slider\"", "id=\"scan-data\"", "id=\"metrics\"",
                "id=\"mirror-table\""):
        assert key in text, key
    assert ab_report.ab["with_mirror"]["mirrors_confirmed"] >= 1
    # the scrubber's scans: every third replayed scan, with folded beams in some
    import json

    data = json.loads(re.search(r'id="scan-data">(.*?)</script>', text, re.S).group(1)
                      .replace("<\\/", "</"))
    assert len(data["scans"]) >= 20 and len(data["bearings"]) == len(data["scans"][0]["r"])
    assert max(len(s["f"]) for s in data["scans"]) > 5
    assert data["mirrors"] and data["map"].startswith("data:image/png;base64,")


def test_diagnose_report_file(diag_report):
    text = _self_contained(diag_report.html)
    findings = diag_report.doc["findings"]
    assert any(f["effect"] == "mirror" for f in findings), [f["effect"] for f in findings]
    assert text.count('class="card finding"') == len(findings)
    assert "Mismatch map" in text and "held-out gain" in text


def test_batch_report_file(batch_report):
    text = _self_contained(batch_report.html)
    assert 'class="sortable" id="results"' in text
    assert text.count('class="failed"') == 4  # the corrupt recording: 2 configs x 2 seeds
    assert (batch_report.out / "report.md").is_file()


# ------------------------------------------------------------------------------ in Chromium


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    exe = chromium()
    if exe is None:
        pytest.skip("Chromium not found (Debian: apt-get install chromium; .ci/run does): "
                    "the reports are not checked in a browser")
    b = Browser.start(tmp_path_factory.mktemp("chromium"), exe)
    yield b
    b.close()


def _check_page(browser, html: Path, name: str, tmp: Path):
    page = browser.load(html)
    shots = {}
    for w in WIDTHS:
        png = page.screenshot(w)
        st = image_stats(png)
        assert st["width"] == w
        assert st["ink"] > 0.05 and st["colours"] > 16, (name, w, st)  # not a blank page
        sw = page.eval("document.documentElement.scrollWidth")
        assert sw <= w + 1, f"{name}: the page scrolls sideways at {w} px ({sw} px wide)"
        shots[w] = png
        (tmp / f"{name}_{w}.png").write_bytes(png)
    keep = os.environ.get("MCL_REPORT_SHOTS")
    if keep:
        Path(keep).mkdir(parents=True, exist_ok=True)
        for w in WIDTHS:
            shutil.copy(tmp / f"{name}_{w}.png", Path(keep) / f"{name}_{w}.png")
    page.collect()
    assert page.console_errors == [], page.console_errors
    assert page.external_requests == [], page.external_requests
    return page


def test_ab_report_in_chromium(browser, ab_report, tmp_path):
    page = _check_page(browser, ab_report.html, "ab", tmp_path)
    dom = page.dom()
    for key in ('id="scan-canvas"', 'id="scan-slider"', 'id="scan-info"', 'id="mirror-table"'):
        assert key in dom, key
    n = page.eval("JSON.parse(document.getElementById('scan-data').textContent).scans.length")
    # the slider scrubs: each position draws its scan (the readout and the canvas follow)
    seen = []
    for k in (0, n // 2, n - 1):
        r = page.eval(f"""(() => {{ const s = document.getElementById('scan-slider');
            s.value = '{k}'; s.dispatchEvent(new Event('input'));
            const c = document.getElementById('scan-canvas');
            const px = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
            let ink = 0;
            for (let i = 0; i < px.length; i += 4) ink += px[i] < 200 || px[i + 2] < 200;
            return [c.dataset.scan, c.dataset.rawDrawn, document.getElementById('scan-info')
                    .textContent, ink]; }})()""")
        assert r[0] == str(k) and int(r[1]) > 20, r
        assert r[2].startswith(f"scan {k + 1} / {n}"), r[2]
        assert r[3] > 500, r
        seen.append(r[2])
    assert len(set(seen)) == 3
    folded = page.eval("(() => { document.getElementById('scan-best').click(); "
                       "return Number(document.getElementById('scan-canvas').dataset.folded) })()")
    assert folded > 5
    page.collect()
    assert page.console_errors == []


def test_diagnose_report_in_chromium(browser, diag_report, tmp_path):
    page = _check_page(browser, diag_report.html, "diagnose", tmp_path)
    dom = page.dom()
    findings = diag_report.doc["findings"]
    for k, f in enumerate(findings):
        assert f'id="finding-{k}" data-effect="{f["effect"]}"' in dom, f["effect"]
    assert page.eval("document.querySelectorAll('article.finding svg.gain-chart rect.fold')"
                     ".length") == sum(len(f["heldout_gain_per_fold"]) for f in findings)
    assert page.eval("document.querySelectorAll('#mismatch img').length") == 1
    assert page.eval("[...document.querySelectorAll('#residuals img')].every(i => "
                     "i.complete && i.naturalWidth > 100)")


def test_batch_report_in_chromium(browser, batch_report, tmp_path):
    page = _check_page(browser, batch_report.html, "batch", tmp_path)
    assert 'id="results"' in page.dom()
    col = page.eval("[...document.querySelectorAll('#results thead th')].findIndex(th => "
                    "th.textContent === 'ATE [m]')")
    assert col >= 0

    def column(click: bool):
        return page.eval(f"""(() => {{ const th = document.querySelectorAll('#results thead th')
            [{col}]; if ({'true' if click else 'false'}) th.click();
            return [th.getAttribute('aria-sort'), [...document.querySelectorAll(
            '#results tbody tr')].map(r => r.cells[{col}].getAttribute('data-v'))]; }})()""")

    state, vals = column(True)
    nums = [float(v) for v in vals if v]
    assert state == "ascending" and nums == sorted(nums) and len(nums) == 4
    assert vals[len(nums):] == [""] * 4  # the failed cells (no ATE) last
    state, vals = column(True)
    nums = [float(v) for v in vals if v]
    assert state == "descending" and nums == sorted(nums, reverse=True)
    assert page.eval("document.querySelectorAll('#distributions img').length") >= 1
