"""mkdocs hooks: what the site adds to the hand-written pages of docs/, from one source each.

* The how-to pages (``docs/*.md``) are the source; they link the way GitHub shows them
  (``health.md``, ``../benchmarks/results/health_kidnap.png``, ``../README.md``). At build time
  a figure under ``benchmarks/results/`` is copied into the site (``img/``), a link to
  ``../README.md`` goes to the landing page (``#architecture``: the architecture page) and a
  link to another file of the repository is named in code, since the site cannot link to it.
* ``cli.md``: every subcommand's ``--help`` from the argparse parser
  (:func:`mcl.cli.parser.build_parser`), so the reference is what the program accepts;
* ``api/*.md``: one page per public module, rendered by mkdocstrings from the docstrings;
* ``architecture.md``: the README's ``## Architecture`` section (one line per module; the
  README keeps it, tests/test_architecture.py checks it names every module);
* in ``index.md``, the README's first two commands (``<!-- readme-commands -->``).

The navigation is mkdocs.yml's; the API reference's pages are added to it here.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
README = ROOT / "README.md"
FIGURES = ROOT / "benchmarks" / "results"
LANDING_FIGURE = "real_fr079_tracking.png"  # docs/index.md shows it (img/...)

#: (page title, modules rendered on it)
API = [
    ("mcl", ["mcl"]),
    ("Localizer", ["mcl.localizer", "mcl.filter", "mcl.estimate"]),
    ("Configuration", ["mcl.config", "mcl.nav2_params"]),
    ("Core types and errors", ["mcl.types", "mcl.errors"]),
    ("Maps and likelihood", ["mcl.maps", "mcl.likelihood", "mcl.mirror_maps", "mcl.mapping"]),
    ("Health and recovery", ["mcl.health", "mcl.kidnap"]),
    ("Recordings and I/O", ["mcl.recording", "mcl.io", "mcl.io.tum", "mcl.io.poses",
                            "mcl.io.carmen"]),
    ("Trajectories and evaluation", ["mcl.trajectory", "mcl.evaluation"]),
    ("Simulator", ["mcl.sim"]),
    ("Diagnosis", ["mcl.diagnosis"]),
    ("Jobs", ["mcl.jobs.localize", "mcl.jobs.ab", "mcl.jobs.simulate", "mcl.jobs.diagnose",
              "mcl.jobs.mapping", "mcl.jobs.batch"]),
    ("Batch", ["mcl.batch", "mcl.batch.manifest", "mcl.batch.report"]),
    ("HTML reports", ["mcl.reports", "mcl.reports.page", "mcl.reports.ab",
                      "mcl.reports.diagnose", "mcl.reports.batch"]),
    ("Mirror stage (mirror_pre)", ["mirror_pre"]),
]

_LINK = re.compile(r"(!?)\[([^\]]*)\]\(([^)\s]+)\)")


def slug(text: str) -> str:
    """GitHub's and Python-Markdown's heading anchor (lower case, punctuation dropped)."""
    text = re.sub(r"[`*_]", "", text).strip().lower()
    text = re.sub(r"[^\w\- ]", "", text)
    return re.sub(r"\s", "-", text)


def api_page(title: str) -> str:
    return "api/" + slug(title).strip("-") + ".md"


def readme_section(title: str) -> str:
    """The body of the README's ``## title`` section (to the next ``## ``, outside fences)."""
    out: list[str] | None = None
    fence = False
    for line in README.read_text(encoding="utf-8").splitlines():
        if line.startswith("```"):
            fence = not fence
        if not fence and line.startswith("## "):
            if out is not None:
                break
            if line[3:].strip() == title:
                out = []
                continue
        if out is not None:
            out.append(line)
    if out is None:
        raise ValueError(f"README.md has no '## {title}' section")
    return "\n".join(out).strip("\n")


def figures_linked() -> set[str]:
    """The benchmarks/results figures the pages (and the README's architecture) show."""
    names = {LANDING_FIGURE}
    texts = [p.read_text(encoding="utf-8") for p in DOCS.glob("*.md")]
    for text in texts:
        for m in _LINK.finditer(text):
            target = m.group(3).split("#")[0]
            if target.startswith("../benchmarks/results/") and target.endswith((".png", ".svg")):
                names.add(Path(target).name)
    return names


def rewrite_links(md: str, here: str = "") -> str:
    """GitHub-relative links of a page in docs/ -> the site's (see the module docstring).
    ``here``: the page's folder inside the site ("" for docs/*.md)."""
    up = "../" * len(Path(here).parts) if here else ""

    def link(m):
        bang, text, target = m.group(1), m.group(2), m.group(3)
        if re.match(r"[a-z]+:", target) or target.startswith("#"):
            return m.group(0)
        path, _, anchor = target.partition("#")
        if not path.startswith("../"):
            return m.group(0)  # a page of the site (or a file beside it)
        repo = path[3:]
        if repo == "README.md":
            page = "architecture.md" if anchor == "architecture" else "index.md"
            return f"{bang}[{text}]({up}{page})"
        if repo.startswith("benchmarks/results/") and repo.endswith((".png", ".svg")) \
                and (ROOT / repo).is_file():
            return f"{bang}[{text}]({up}img/{Path(repo).name})"
        return f"{text} (`{repo}`)" if text.strip("`") != repo else f"`{repo}`"

    out, fence = [], False
    for line in md.splitlines():
        if line.startswith("```"):
            fence = not fence
        out.append(line if fence else _LINK.sub(link, line))
    return "\n".join(out) + ("\n" if md.endswith("\n") else "")


def _cli_markdown() -> str:
    sys.path.insert(0, str(ROOT))
    os.environ["COLUMNS"] = "100"
    from mcl.cli.parser import build_parser

    parser = build_parser()
    parts = ["# CLI reference", "",
             "Generated from the program's argument parser (`mcl.cli.parser.build_parser`) "
             "when the site is built: each command's `--help`. Errors are one line on stderr "
             "and exit code 2; units are metres and radians, frames per REP 103/105.", ""]

    def walk(p: argparse.ArgumentParser, name: str, depth: int) -> None:
        parts.extend([f"{'#' * depth} `{name}`", "", "```text", p.format_help().rstrip(),
                      "```", ""])
        for action in p._actions:  # argparse keeps its subparsers here
            if isinstance(action, argparse._SubParsersAction):
                for sub_name, sub in action.choices.items():
                    walk(sub, f"{name} {sub_name}", min(depth + 1, 3))

    walk(parser, "mcl", 2)
    return "\n".join(parts)


def _architecture_markdown() -> str:
    body = readme_section("Architecture")
    # the README links from the repository's root: docs/x.md -> x.md, other files -> ../x
    body = _LINK.sub(lambda m: f"{m.group(1)}[{m.group(2)}]("
                     f"{m.group(3)[5:] if m.group(3).startswith('docs/') else '../' + m.group(3)})"
                     if not re.match(r"[a-z]+:|#", m.group(3)) else m.group(0), body)
    return ("# Architecture\n\nThe README's architecture section (one line per module), as "
            "it is.\n\n" + rewrite_links(body) + "\n")


def _api_markdown(title: str, modules: list[str]) -> str:
    body = [f"# {title}", ""]
    for m in modules:
        body += [f"::: {m}", ""]
    return "\n".join(body)


def _generated() -> dict[str, str]:
    pages = {"cli.md": _cli_markdown(), "architecture.md": _architecture_markdown()}
    api_index = ["# API reference", "", "From the docstrings (mkdocstrings). The library never "
                 "prints or exits; errors are the typed exceptions of `mcl.errors`.", ""]
    for title, mods in API:
        name = api_page(title)
        pages[name] = _api_markdown(title, mods)
        api_index.append(f"- [{title}]({Path(name).name}): " + ", ".join(f"`{m}`" for m in mods))
    pages["api/index.md"] = "\n".join(api_index) + "\n"
    return pages


def on_config(config):
    api = ["api/index.md"] + [{t: api_page(t)} for t, _ in API]
    nav = []
    for entry in config["nav"]:
        if isinstance(entry, dict) and "API reference" in entry:
            entry = {"API reference": api}
        nav.append(entry)
    config["nav"] = nav
    return config


def readme_commands() -> str:
    """The README's first two ``bash`` blocks (its contract: the main job, the tests)."""
    blocks = re.findall(r"```bash\n.*?```", README.read_text(encoding="utf-8"), re.S)[:2]
    return "\n\n".join(blocks)


def on_page_markdown(markdown, page, config, files):
    if page.file.src_uri == "index.md":
        markdown = markdown.replace("<!-- readme-commands -->", readme_commands())
    if page.file.generated_by is None:  # a page of docs/, written for GitHub as well
        markdown = rewrite_links(markdown, os.path.dirname(page.file.src_uri))
    return markdown


def on_files(files, config):
    from mkdocs.structure.files import File

    for name, text in _generated().items():
        files.append(File.generated(config, name, content=text))
    for name in sorted(figures_linked()):
        src = FIGURES / name
        if src.is_file():
            files.append(File.generated(config, f"img/{name}", content=src.read_bytes()))
    return files
