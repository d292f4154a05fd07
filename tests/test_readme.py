"""The README is the landing page: its first two commands are the main job and the tests (the
ones CI and the docs promise), and every topic page of docs/ is one click away from it."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def test_first_commands_are_main_job_and_tests():
    blocks = re.findall(r"```bash\n(.*?)```", README, re.S)
    assert "mcl localize" in blocks[0] and "pip install -e ." in blocks[0]
    assert len(blocks[0].strip().splitlines()) == 1
    test_cmd = blocks[1].strip()
    assert len(test_cmd.splitlines()) == 1, test_cmd  # one line, as CI runs it
    assert test_cmd.startswith('pip install -e ".[test]" && python -m pytest'), test_cmd
    assert test_cmd in (ROOT / ".ci" / "run").read_text()
    # they are the README's first lines: nothing but the title and their captions before them
    before = README.split("```bash", 1)[0]
    assert len(before.splitlines()) <= 10


def test_readme_links_every_docs_page_and_they_resolve():
    links = re.findall(r"\]\(([^)\s#]+)(?:#[^)]*)?\)", README)
    for target in links:
        if not re.match(r"[a-z]+:", target):
            assert (ROOT / target).exists(), target  # relative: works on GitHub too
    pages = {p.relative_to(ROOT).as_posix() for p in (ROOT / "docs").glob("*.md")}
    assert pages - {"docs/index.md"} <= set(links), pages - set(links)
    # the topics other issues asked the README to explain: a line with a link each
    for page in ("health.md", "mirrors.md", "batch.md", "diagnose-against-simulator.md",
                 "performance.md", "watching.md"):
        line = next(x for x in README.splitlines() if f"(docs/{page})" in x)
        assert len(line) > 60, line  # a summary, not a bare link


def test_readme_is_a_landing_page():
    """What it is, the two commands, one figure, links, the architecture: the long text is
    in docs/."""
    head = README.split("\n## Architecture", 1)[0]
    assert len(head.splitlines()) <= 80
    assert len(re.findall(r"!\[[^\]]*\]\(", head)) == 1
    assert "## Architecture" in README


def test_shipped_configs_load():
    from mcl.config import Config, load_config

    assert load_config(ROOT / "configs" / "default.yaml") == Config()
    nav2 = load_config(ROOT / "configs" / "nav2_amcl_params.yaml")
    assert nav2.laser.combination == "nav2" and nav2.motion.kind == "differential"
