"""The documentation: the pages of docs/ (the source of the how-tos; links that work on GitHub
and resolve), the library example that runs as printed, the nav2 parameter table that is the
code's; and the site built with warnings as errors (``mkdocs build --strict``): the API
reference from the docstrings (mkdocstrings), the CLI reference from the argument parser, the
architecture page from the README's section (docs/hooks.py), the landing page."""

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


def test_every_page_is_in_the_site_and_its_nav(site):
    pages = sorted(p.stem for p in (ROOT / "docs").glob("*.md"))
    nav = (site / "index.html").read_text(encoding="utf-8")
    for name in pages + ["cli", "architecture"]:
        assert (site / f"{name}.html").is_file(), name
        assert f'href="{name}.html"' in nav or name == "index", name
    assert "Is it lost?" in _text(site / "health.html")
    assert '<img alt="kidnap: error and health over time" src="img/health_kidnap.png"' in \
        (site / "health.html").read_text(encoding="utf-8")
    arch = _text(site / "architecture.html")
    assert "mcl/" in arch and "mirror_pre/" in arch and "verification.py" in arch


def test_api_reference_from_docstrings(site):
    text = _text(site / "api" / "localizer.html")
    assert "mcl.localizer" in text and "Monte Carlo localization of a planar robot" in text
    assert "set_pose" in text
    rep = _text(site / "api" / "html-reports.html")
    assert "write_ab_html" in rep and "Page" in rep


# ------------------------------------------------------------------------ docs/ as source


GENERATED = {"cli.md", "architecture.md"}


def _links(md: str) -> list[str]:
    md = re.sub(r"```.*?```", "", md, flags=re.S)
    return re.findall(r"\]\(([^)\s]+)\)", md)


def test_pages_link_like_github_and_resolve():
    """Relative links from docs/*.md reach a page or a file (as GitHub shows them), and each
    page's anchors into another page exist there."""
    sys.path.insert(0, str(ROOT / "docs"))
    from hooks import slug

    for page in (ROOT / "docs").glob("*.md"):
        for target in _links(page.read_text(encoding="utf-8")):
            if re.match(r"[a-z]+:", target):
                continue
            path, _, anchor = target.partition("#")
            dest = (page.parent / path).resolve() if path else page
            if path in GENERATED or path.startswith("api/"):
                continue  # a page of the site only (docs/hooks.py)
            assert dest.exists(), (page.name, target)
            if anchor and dest.suffix == ".md" and dest.parent == page.parent:
                heads = re.findall(r"^#{1,6} (.+)$", dest.read_text(encoding="utf-8"), re.M)
                assert anchor in {slug(h) for h in heads}, (page.name, target)


def test_library_example_runs(monkeypatch, capsys):
    code = re.findall(r"```python\n(.*?)```", (ROOT / "docs" / "library.md").read_text(),
                      re.S)[0]
    assert len(code.strip().splitlines()) <= 12
    monkeypatch.chdir(ROOT)
    exec(compile(code, "docs/library.md", "exec"), {})
    out = capsys.readouterr().out
    assert "Pose2D(" in out and ("True" in out or "False" in out)


def test_nav2_parameter_table_is_the_code_s():
    """docs/node.md's table of nav2 keys is mcl.nav2_params.parameter_table(), row by row."""
    from mcl.nav2_params import parameter_table

    text = (ROOT / "docs" / "node.md").read_text(encoding="utf-8")
    text = text.split("| nav2 key | nav2 default | mcl |", 1)[1].split("\n\n", 1)[0]
    rows = re.findall(r"^\| `([^`]+)` \| (.*?) \| (.*) \|$", text, re.M)
    assert [(k, d, w) for k, d, w in rows] == [(k, d, w) for k, d, w in parameter_table()]
