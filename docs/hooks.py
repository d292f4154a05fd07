"""mkdocs hooks: the pages generated at build time, from one source each.

* ``howto/*.md``: the README's ``## `` sections, one page each (links between them and to
  the repository's files rewritten: a section anchor points at its page, a figure under
  benchmarks/results/ is copied into the site, another file of the repository is named in
  code, since the site cannot link to it);
* ``cli.md``: every subcommand's ``--help`` from the argparse parser
  (:func:`mcl.cli.parser.build_parser`), so the reference is what the program accepts;
* ``api/*.md``: one page per public module, rendered by mkdocstrings from the docstrings;
* in ``index.md``, the README's first two commands (``<!-- readme-commands -->``).

The navigation is set here as well (every generated page is in it).
"""

from __future__ import annotations

import argparse
import os
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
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


def slug(text: str) -> str:
    """GitHub's and Python-Markdown's heading anchor (lower case, punctuation dropped)."""
    text = re.sub(r"[`*_]", "", text).strip().lower()
    text = re.sub(r"[^\w\- ]", "", text)
    return re.sub(r"\s", "-", text)


def page_name(title: str) -> str:
    return "howto/" + (slug(title).strip("-") or "section") + ".md"


def readme_sections() -> list[tuple[str, str]]:
    """(title, markdown) of each ``## `` section of the README, outside code fences; the
    text before the first is the landing page's and is left out."""
    out: list[tuple[str, list[str]]] = []
    fence = False
    for line in README.read_text(encoding="utf-8").splitlines():
        if line.startswith("```"):
            fence = not fence
        if not fence and line.startswith("## "):
            out.append((line[3:].strip(), []))
            continue
        if out:
            out[-1][1].append(line)
    return [(t, "\n".join(body)) for t, body in out]


def _anchors(sections) -> dict[str, str]:
    """anchor -> page of every heading of every section."""
    where = {}
    for title, body in sections:
        page = page_name(title)
        where[slug(title)] = page
        fence = False
        for line in body.splitlines():
            if line.startswith("```"):
                fence = not fence
            m = None if fence else re.match(r"#{3,6} (.+)", line)
            if m:
                where.setdefault(slug(m.group(1)), page)
    return where


def _rewrite(md: str, here: str, anchors: dict, figures: set) -> str:
    def link(m):
        bang, text, target = m.group(1), m.group(2), m.group(3)
        if re.match(r"[a-z]+:", target):
            return m.group(0)
        if target.startswith("#"):
            page = anchors.get(target[1:])
            if page is None:
                return text
            return f"[{text}]({os.path.relpath(page, os.path.dirname(here))}{target})" \
                if page != here else m.group(0)
        path = target.split("#")[0]
        if path.startswith("docs/") and path.endswith(".md") and (ROOT / path).is_file():
            return f"[{text}]({os.path.relpath(path[5:], os.path.dirname(here))})"
        if path.startswith("benchmarks/results/") and path.endswith((".png", ".svg")) \
                and (ROOT / path).is_file():
            name = Path(path).name
            figures.add(name)
            return f"{bang}[{text}](../img/{name})"
        return f"{text} (`{target}`)" if text.strip("`") != target else f"`{target}`"

    out, fence = [], False
    for line in md.splitlines():
        if line.startswith("```"):
            fence = not fence
        out.append(line if fence else re.sub(r"(!?)\[([^\]]*)\]\(([^)\s]+)\)", link, line))
    return "\n".join(out)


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


def _api_markdown(title: str, modules: list[str]) -> str:
    body = [f"# {title}", ""]
    for m in modules:
        body += [f"::: {m}", ""]
    return "\n".join(body)


def _generated(config):
    sections = readme_sections()
    anchors = _anchors(sections)
    figures: set[str] = {LANDING_FIGURE}
    pages = {}
    for title, body in sections:
        name = page_name(title)
        pages[name] = f"# {title}\n\n" + _rewrite(body, name, anchors, figures) + "\n"
    index = ["# How-to", "", "The README's sections, one page each (the README is the landing "
             "page; these pages are generated from it when the site is built).", ""]
    index += [f"- [{t}]({Path(page_name(t)).name})" for t, _ in sections]
    pages["howto/index.md"] = "\n".join(index) + "\n"
    pages["cli.md"] = _cli_markdown()
    api_index = ["# API reference", "", "From the docstrings (mkdocstrings). The library never "
                 "prints or exits; errors are the typed exceptions of `mcl.errors`.", ""]
    for title, mods in API:
        name = "api/" + slug(title).strip("-") + ".md"
        pages[name] = _api_markdown(title, mods)
        api_index.append(f"- [{title}]({Path(name).name}): " + ", ".join(f"`{m}`" for m in mods))
    pages["api/index.md"] = "\n".join(api_index) + "\n"
    return sections, pages, figures


def on_config(config):
    sections, pages, _ = _generated(config)
    config["nav"] = [
        {"Home": "index.md"},
        {"How-to": ["howto/index.md"] + [{t.replace("`", ""): page_name(t)}
                                         for t, _ in sections]},
        {"CLI reference": "cli.md"},
        {"Reports": "reports.md"},
        {"API reference": ["api/index.md"] + [{t: "api/" + slug(t).strip("-") + ".md"}
                                              for t, _ in API]},
    ]
    return config


def readme_commands() -> str:
    """The README's first two ``bash`` blocks (its contract: the main job, the tests)."""
    blocks = re.findall(r"```bash\n.*?```", README.read_text(encoding="utf-8"), re.S)[:2]
    return "\n\n".join(blocks)


def on_page_markdown(markdown, page, config, files):
    if page.file.src_uri == "index.md":
        return markdown.replace("<!-- readme-commands -->", readme_commands())
    return markdown


def on_files(files, config):
    from mkdocs.structure.files import File

    _, pages, figures = _generated(config)
    for name, text in pages.items():
        files.append(File.generated(config, name, content=text))
    for name in sorted(figures):
        src = FIGURES / name
        if src.is_file():
            files.append(File.generated(config, f"img/{name}", content=src.read_bytes()))
    return files
