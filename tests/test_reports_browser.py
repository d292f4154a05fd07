"""The ``report.html`` pages in a real browser: the page builder, and ``mcl batch``'s report.

Each report is checked as a file (self-contained: no http(s) URL, no external script, style
or image) and in headless Chromium, driven over the DevTools protocol on a pipe
(tests/browser_check.py): no console error or uncaught exception, no request leaving the file,
screenshots at 390 px (a phone) and 1280 px (a laptop) that are not blank and do not scroll
sideways, the key elements in the DOM and their scripts working. Without Chromium the browser
tests skip (``.ci/run`` installs Debian's ``chromium``); ``MCL_REPORT_SHOTS=DIR`` keeps the
screenshots.

The pages of the other jobs are checked where their runs are made once already:
``mcl ab``'s in tests/mirror_pre/test_mirror_ab.py (the corridor A/B run), ``mcl diagnose``'s
in tests/diagnosis/test_diagnosis_report_html.py (the concealed mirror and glass case). Here:
five batch cells (two configs x two seeds of ``localize`` on the short ``small_bag`` drive, and
a corrupt recording that fails) with their report.
"""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import pytest
from browser_check import browser_or_skip, check_page, self_contained

from mcl.reports.page import Page, json_script, table

FAST = {"particle_filter": {"min_particles": 100, "max_particles": 200},
        "laser": {"max_beams": 30}}


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    b = browser_or_skip(tmp_path_factory.mktemp("chromium"))
    yield b
    b.close()


@pytest.fixture(scope="module")
def batch_report(small_bag, helpers, tmp_path_factory):
    from mcl.batch.cells import expand
    from mcl.batch.manifest import parse_manifest
    from mcl.batch.report import write_report
    from mcl.jobs.batch import run_cell

    d = tmp_path_factory.mktemp("batch_report")
    (d / "broken.bag").write_bytes(b"#ROSBAG V2.0\n" + bytes(range(256)))
    p = small_bag.drive.initial_pose
    man = {"runs": [{"name": "small", "recording": str(small_bag.bag),
                     "map": str(helpers.DEMO_MAP), "gt": str(small_bag.truth_tum),
                     "initial_pose": [p.x, p.y, p.yaw]},
                    {"recording": "broken.bag", "map": str(helpers.DEMO_MAP)}],
           "configs": {"fast": FAST, "fewer": {**FAST, "laser": {"max_beams": 20}}},
           "seeds": [0, 1], "jobs": ["localize"]}
    m = parse_manifest(man, d / "m.yaml")
    rows = []
    for cell in expand(m):
        row = run_cell(cell.payload(d))
        rows.append({**row, "name": cell.run.name, "config": cell.config_name,
                     "seed": cell.seed, "job": cell.job})
    files = write_report(d, rows, m, SimpleNamespace(n_skipped=0, workers=0, notes=[]))
    return SimpleNamespace(out=d, html=d / "report.html", rows=rows, files=files)


# ------------------------------------------------------------------------------ the builder


def test_page_escapes_text_and_embedded_data(tmp_path):
    page = Page("<b>title</b>", kind="t")
    page.section("a & b", table(["x<y"], [["</td><script>alert(1)</script>"]]), id="s")
    page.embed({"s": "</script><script>alert(2)</script>", "nan": float("nan")}, "data")
    html = page.write(tmp_path / "p.html").read_text()
    assert "<b>title</b>" not in html and "&lt;b&gt;title&lt;/b&gt;" in html
    assert "alert(1)</script>" not in html and "alert(2)</script>" not in html
    assert '"nan":null' in json_script({"nan": float("nan")}, "x")
    with pytest.raises(ValueError):
        page.script("document.write('</script>')")
    self_contained(tmp_path / "p.html")


def test_pages_of_degenerate_runs(tmp_path, helpers):
    """Nothing ok, nothing found, nothing to scrub: the pages say so instead of failing."""
    from mcl.reports import ab_html, batch_html, diagnose_html

    man = SimpleNamespace(configs=[SimpleNamespace(name="a")], path="m.yaml", runs=[1],
                          seeds=[0], jobs=["localize"])
    row = {"name": "x", "config": "a", "seed": 0, "job": "localize", "status": "failed",
           "error": "boom <b>"}
    pages = []
    h = batch_html(tmp_path, [row], man, SimpleNamespace(n_skipped=0, workers=0, notes=[]), {})
    assert "boom &lt;b&gt;" in h and "No cell with ground truth" in h
    pages.append(h)
    h = diagnose_html(tmp_path, {"findings": [], "rejected": [], "notes": [],
                                 "fit": {"before": {"residual_rmse_m": float("nan")},
                                         "after": {}}}, [])
    assert "Nothing significant is missing" in h
    pages.append(h)
    ab = {"with_mirror": {"ate_m": None, "error": "x"}, "without_mirror": {},
          "difference": {}, "map": str(helpers.DEMO_MAP), "recording": "r", "gt": None}
    h = ab_html(tmp_path, ab, {}, {})
    assert "nothing to scrub" in h and "No ground truth" in h and "with mirror run: x" in h
    pages.append(h)
    for k, text in enumerate(pages):
        (tmp_path / f"p{k}.html").write_text(text)
        self_contained(tmp_path / f"p{k}.html")


# ------------------------------------------------------------------------------ mcl batch


def test_batch_report_file(batch_report):
    text = self_contained(batch_report.html)
    assert batch_report.files["report_html"] == str(batch_report.html)
    assert 'class="sortable" id="results"' in text
    assert text.count('class="failed"') == 4  # the corrupt recording: 2 configs x 2 seeds
    assert (batch_report.out / "report.md").is_file()  # kept
    assert 'id="fig-error_by_config"' in text and 'id="fig-config_deltas"' in text


def test_batch_report_in_chromium(browser, batch_report, tmp_path):
    page = check_page(browser, batch_report.html, "batch", tmp_path)
    assert 'id="results"' in page.dom()
    col = page.eval("[...document.querySelectorAll('#results thead th')].findIndex(th => "
                    "th.textContent === 'ATE [m]')")
    assert col >= 0

    def click():
        return page.eval(f"""(() => {{ const th = document.querySelectorAll(
            '#results thead th')[{col}]; th.click();
            return [th.getAttribute('aria-sort'), [...document.querySelectorAll(
            '#results tbody tr')].map(r => r.cells[{col}].getAttribute('data-v'))]; }})()""")

    state, vals = click()
    nums = [float(v) for v in vals if v]
    assert state == "ascending" and nums == sorted(nums) and len(nums) == 4
    assert vals[len(nums):] == [""] * 4  # the failed cells (no ATE) last
    state, vals = click()
    nums = [float(v) for v in vals if v]
    assert state == "descending" and nums == sorted(nums, reverse=True)
    assert vals[len(nums):] == [""] * 4
    # a text column sorts too (by the recording name: broken before small)
    names = page.eval("""(() => { document.querySelectorAll('#results thead th')[0].click();
        return [...document.querySelectorAll('#results tbody tr')].map(r =>
        r.cells[0].textContent); })()""")
    assert names == sorted(names)
    assert page.eval("[...document.querySelectorAll('#distributions img')].every(i => "
                     "i.complete && i.naturalWidth > 100)")
    page.collect()
    assert page.console_errors == []


def test_reports_are_written_next_to_report_md(batch_report):
    """The job writes report.html beside report.md (the Markdown report stays)."""
    for name in ("report.md", "report.html", "results.csv"):
        assert (Path(batch_report.out) / name).is_file(), name


# ------------------------------------------------------------------------------ mcl ab, plain


@pytest.fixture(scope="module")
def ab_plain(small_bag, helpers, tmp_path_factory):
    """``mcl ab`` where nothing is a mirror and there is no ground truth (the demo office)."""
    from mcl.config import Config
    from mcl.jobs.ab import run_ab

    out = tmp_path_factory.mktemp("ab_plain")
    p = small_bag.drive.initial_pose
    ab = run_ab(small_bag.bag, helpers.DEMO_MAP, out, initial_pose=(p.x, p.y, p.yaw),
                config=Config().replace(**FAST), workers=1, mcap=False)  # = mcl ab --no-mcap
    return SimpleNamespace(out=out, html=out / "report.html", ab=ab)


def test_ab_report_without_mirrors_or_ground_truth(browser, ab_plain, tmp_path):
    """No confirmed mirror, no --gt: the page says so, and the scrubber shows the raw scans."""
    text = self_contained(ab_plain.html)
    assert "No ground truth (--gt)" in text
    assert ab_plain.ab["with_mirror"]["mirror_beam_share"] == 0.0
    assert "folded no beam" in text
    for arm in ("with_mirror", "without_mirror"):  # --no-mcap: no run.mcap in either arm
        assert (ab_plain.out / arm / "trajectory.tum").is_file()
        assert not (ab_plain.out / arm / "run.mcap").exists()
    assert "run.mcap" not in text
    page = check_page(browser, ab_plain.html, "ab_plain", tmp_path)
    r = page.eval("""(() => { const s = document.getElementById('scan-slider');
        s.value = '3'; s.dispatchEvent(new Event('input'));
        const c = document.getElementById('scan-canvas');
        return [c.dataset.scan, Number(c.dataset.rawDrawn), Number(c.dataset.folded)]; })()""")
    assert r[0] == "3" and r[1] > 100 and r[2] == 0, r
    page.collect()
    assert page.console_errors == []
