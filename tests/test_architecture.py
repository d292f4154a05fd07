"""The layout holds (issue 16): no import cycle inside the diagnosis and the simulator, their
dependencies point down (never to I/O, the jobs or the CLI), no private name imported across
modules, modules of a readable size, the effects registry covers the simulator's effects, one
rmse and one jackknife, and the README's ARCHITECTURE section names every module."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("mcl/diagnosis", "mcl/sim")
MAX_LINES = 600


def modules(pkg: str) -> dict[str, Path]:
    out = {}
    for p in sorted((ROOT / pkg).rglob("*.py")):
        parts = list(p.relative_to(ROOT).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = p
    return out


ALL = {name: path for pkg in PACKAGES for name, path in modules(pkg).items()}


def imports(name: str, path: Path, table: dict | None = None) -> list[tuple[str, list[str]]]:
    """(imported module, names taken from it) for every import in the file (any depth);
    ``from pkg import sub`` resolves to the module pkg.sub where ``table`` (default: ALL)
    has it."""
    table = ALL if table is None else table
    is_pkg = path.name == "__init__.py"
    here = name.split(".") if is_pkg else name.split(".")[:-1]
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out += [(a.name, []) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = here[:len(here) - (node.level - 1)] if node.level else []
            mod = ".".join(base + (node.module.split(".") if node.module else []))
            names = [a.name for a in node.names]
            subs = [n for n in names if f"{mod}.{n}" in table]
            out += [(f"{mod}.{n}", []) for n in subs]
            rest = [n for n in names if n not in subs]
            if rest or not subs:
                out.append((mod, rest))
    return out


def test_no_import_cycle():
    graph = {m: {t for t, _ in imports(m, p) if t in ALL and t != m} for m, p in ALL.items()}
    assert "mcl.diagnosis.residuals" in graph["mcl.diagnosis.model"]  # the graph is resolved
    assert "mcl.sim.scene" in graph["mcl.sim.world"]
    # a package importing its own submodules is its interface; a submodule importing its
    # package (or an ancestor's __init__) back would close a cycle and is counted
    cycles = find_cycles(graph)
    assert not cycles, cycles


def find_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The import cycles of a module graph (depth-first, each found once)."""
    state: dict[str, int] = {}
    cycles = []

    def visit(m, stack):
        state[m] = 1
        for t in sorted(graph[m]):
            if state.get(t) == 1:
                cycles.append(stack[stack.index(t):] + [t])
            elif t not in state:
                visit(t, stack + [t])
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])
    return cycles


@pytest.mark.parametrize("pkg, banned", [
    ("mcl.diagnosis", ("mcl.io", "mcl.jobs", "mcl.cli", "mcl.localizer", "rosbags")),
    ("mcl.sim", ("mcl.io", "mcl.jobs", "mcl.cli", "mcl.localizer", "mcl.diagnosis", "rosbags")),
])
def test_dependencies_point_down(pkg, banned):
    bad = [(m, t) for m, p in ALL.items() if m.startswith(pkg) for t, _ in imports(m, p)
           if t.startswith(banned)]
    assert not bad, bad


def module_aliases(path: Path) -> set[str]:
    """Names a file binds to modules of the packages (``from . import fit as _fit``)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            for a in node.names:
                if isinstance(node, ast.Import) or a.name[0].islower():
                    out.add(a.asname or a.name.split(".")[0])
    return out


def test_no_private_name_is_imported_across_modules():
    bad = [(m, t, n) for m, p in ALL.items() for t, names in imports(m, p) for n in names
           if n.startswith("_") and t != "__future__"]
    for m, p in ALL.items():  # nor reached through a module: other_module._private
        aliases = module_aliases(p)
        bad += [(m, node.value.id, node.attr) for node in ast.walk(ast.parse(p.read_text()))
                if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                and node.value.id in aliases and node.attr.startswith("_")
                and not node.attr.startswith("__")]
    assert not bad, bad


def test_modules_are_of_a_readable_size():
    sizes = {m: len(p.read_text().splitlines()) for m, p in ALL.items()}
    assert all(n <= MAX_LINES for n in sizes.values()), {m: n for m, n in sizes.items()
                                                         if n > MAX_LINES}


def test_the_registry_covers_every_effect_of_the_simulator_once():
    from mcl.diagnosis.effects import EFFECTS, FAMILIES, FAMILY_OF, MAP_FINDINGS
    from mcl.sim import EFFECT_TYPES

    # (map_error is a finding about the map, not an effect the simulator replays)
    assert sorted(set(EFFECTS) - set(MAP_FINDINGS)) == sorted(EFFECT_TYPES)
    assert sum(len(f.effects) for f in FAMILIES) == len(FAMILY_OF)
    for f in FAMILIES:
        for method in ("fit", "explain", "profile", "significant"):
            assert callable(getattr(f, method)), (f, method)


def test_one_rmse_and_one_jackknife():
    src = "\n".join(p.read_text() for m, p in ALL.items() if m.startswith("mcl.diagnosis"))
    assert len(re.findall(r"^def (_?rmse)\(", src, re.M)) == 1
    assert len(re.findall(r"^def (_?jk|_?jackknife_std)\(", src, re.M)) == 1
    assert "np.sqrt((kk - 1)" not in src and "math.sqrt((k - 1)" not in src
    from mcl.diagnosis.model import jackknife, jackknife_std, rmse

    rng = np.random.default_rng(3)
    r = np.concatenate([rng.normal(0, 0.05, 200), [np.nan, np.inf, 0.7, -0.9]])
    fin = r[np.isfinite(r)]
    assert rmse(r) == pytest.approx(np.sqrt(np.mean(fin[np.abs(fin) < 0.5] ** 2)), rel=1e-12)
    assert rmse(r, np.inf) == pytest.approx(np.sqrt(np.mean(fin ** 2)), rel=1e-12)
    assert np.isnan(rmse(np.array([np.nan]))) and np.isnan(rmse(np.zeros(0)))
    v = rng.normal(size=(5, 4))  # fold estimates of 4 parameters
    naive = [np.sqrt(4 / 5 * sum((v[i, j] - v[:, j].mean()) ** 2 for i in range(5)))
             for j in range(4)]
    assert np.allclose(jackknife_std(v), naive)
    assert jackknife_std(v[:, 0]) == pytest.approx(naive[0])
    assert jackknife_std([1.0]) == 0.0 and jackknife_std([]) == 0.0
    assert jackknife([{"a": 1.0}, {"a": 3.0}], ["a"]) == {"a": pytest.approx(1.0)}


def test_readme_architecture_names_every_module():
    readme = (ROOT / "README.md").read_text()
    section = readme.split("## Architecture", 1)[1]
    for m, p in ALL.items():
        word = p.name if p.name != "__init__.py" else p.parent.name + "/"
        assert word in section, m
