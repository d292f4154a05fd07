"""``mcl diagnose``'s report.html (mcl.reports.diagnose) for the concealed mirror and glass
case: self-contained, and in headless Chromium (tests/browser_check.py; skipped without
Chromium) without console errors or requests, readable at 390 px and 1280 px, with the
mismatch map, each finding with its evidence (held-out gain per fold, RMSE before / after)
and the residuals before / after."""

from __future__ import annotations

import pytest
from browser_check import browser_or_skip, check_page, self_contained


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    b = browser_or_skip(tmp_path_factory.mktemp("chromium"))
    yield b
    b.close()


def test_diagnose_report_file(specular_case):
    html = specular_case["out"] / "report.html"
    text = self_contained(html)
    findings = specular_case["doc"]["findings"]
    assert {"mirror", "glass"} <= {f["effect"] for f in findings}
    assert text.count('class="card finding"') == len(findings)
    for f in findings:
        assert f'data-effect="{f["effect"]}"' in text
    assert 'id="mismatch"' in text and 'id="residuals"' in text
    assert (specular_case["out"] / "report.md").is_file()  # kept


def test_diagnose_report_in_chromium(browser, specular_case, tmp_path):
    page = check_page(browser, specular_case["out"] / "report.html", "diagnose", tmp_path)
    dom = page.dom()
    findings = specular_case["doc"]["findings"]
    for k, f in enumerate(findings):
        assert f'id="finding-{k}" data-effect="{f["effect"]}"' in dom, f["effect"]
    # the evidence: one bar per cross-validation fold, the RMSE before / after
    assert page.eval("document.querySelectorAll('article.finding svg.gain-chart rect.fold')"
                     ".length") == sum(len(f["heldout_gain_per_fold"]) for f in findings)
    assert page.eval("document.querySelectorAll('article.finding svg.rmse-chart')"
                     ".length") == len(findings)
    assert page.eval("document.querySelectorAll('#mismatch img').length") == 1
    assert page.eval("[...document.querySelectorAll('#residuals img, #mismatch img')].every("
                     "i => i.complete && i.naturalWidth > 100)")
