"""The documentation site builds with warnings as errors (``mkdocs build --strict``): the API
reference from the docstrings (mkdocstrings), the CLI reference from the argument parser and
the how-to pages from the README's sections (docs/hooks.py), the landing page."""

from __future__ import annotations

import html as html_mod
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    for mod in ("mkdocs", "material", "mkdocstrings", "mkdocstrings_handlers.python"):
        pytest.importorskip(mod, reason=f"{mod} not installed (pip install -e '.[docs]')")
    out = tmp_path_factory.mktemp("site")
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1", "PYTHONPATH": str(ROOT)}
    p = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir",
                        str(out), "--config-file", str(ROOT / "mkdocs.yml")], cwd=ROOT,
                       env=env, capture_output=True, text=True, timeout=300, check=False)
    assert p.returncode == 0, p.stderr[-4000:]
    assert "WARNING" not in p.stderr, p.stderr[-4000:]
    return out


def _text(path: Path) -> str:
    t = path.read_text(encoding="utf-8")
    t = re.sub(r"<script.*?</script>", " ", t, flags=re.S)
    return re.sub(r"\s+", " ", re.sub(r"<[^>]+>", " ", t))


def test_landing_page_has_the_two_commands_and_a_figure(site):
    html = (site / "index.html").read_text(encoding="utf-8")
    readme = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```bash\n(.*?)```", readme, re.S)[:2]
    codes = [html_mod.unescape(re.sub(r"<[^>]+>", "", c)).strip()
             for c in re.findall(r"<code[^>]*>(.*?)</code>", html, re.S)]
    for b in blocks:  # the README's two commands, as they are
        assert b.strip() in codes, b
    assert re.search(r'<img[^>]+src="img/real_fr079_tracking.png"', html)
    assert (site / "img" / "real_fr079_tracking.png").stat().st_size > 10_000


def test_cli_reference_is_the_parser(site):
    sys.path.insert(0, str(ROOT))
    from mcl.cli.parser import build_parser

    text = _text(site / "cli.html")
    sub = next(a for a in build_parser()._actions if a.__class__.__name__ ==
               "_SubParsersAction")
    for name, p in sub.choices.items():
        assert f"mcl {name}" in text, name
        for a in p._actions:
            for opt in a.option_strings:
                assert opt in text, (name, opt)


def test_howtos_are_the_readme_sections(site):
    readme = (ROOT / "README.md").read_text()
    titles = [t for t in re.findall(r"^## (.+)$", readme, re.M)]
    pages = sorted(p.name for p in (site / "howto").glob("*.html"))
    assert len(pages) == len(titles) + 1  # + the index
    assert "Is it lost?" in _text(site / "howto" / "is-it-lost.html")


def test_api_reference_from_docstrings(site):
    text = _text(site / "api" / "localizer.html")
    assert "mcl.localizer" in text and "Monte Carlo localization of a planar robot" in text
    assert "set_pose" in text
    rep = _text(site / "api" / "html-reports.html")
    assert "write_ab_html" in rep and "Page" in rep
