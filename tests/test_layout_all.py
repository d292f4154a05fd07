"""The layout rules over the whole product (mcl and mirror_pre), beyond the diagnosis and the
simulator that tests/test_architecture.py checks in detail: no import cycle, no private name
imported across modules, modules of a readable size, numba kernels that import only numpy /
numba, mirror_pre independent of the localizer, rosbags / DDS / Dask each behind one package."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest
from test_architecture import MAX_LINES, find_cycles, imports, module_aliases

ROOT = Path(__file__).resolve().parents[1]


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in ("mcl", "mirror_pre"):
        for p in sorted((ROOT / pkg).rglob("*.py")):
            parts = list(p.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = p
    return out


MODULES = _modules()


IMPORTS = {m: imports(m, p, MODULES) for m, p in MODULES.items()}


def test_no_import_cycle_anywhere():
    graph = {m: {t for t, _ in IMPORTS[m] if t in MODULES and t != m} for m in MODULES}
    assert "mcl.localizer" in graph["mcl.jobs.localize"]  # the graph is resolved
    cycles = find_cycles(graph)
    assert not cycles, cycles


def test_no_private_name_is_imported_across_modules_anywhere():
    bad = [(m, t, n) for m in MODULES for t, names in IMPORTS[m] for n in names
           if n.startswith("_") and not n.startswith("__")]
    for m, p in MODULES.items():  # nor reached through a module: other_module._private
        aliases = module_aliases(p) - {"os", "sys"}  # os._exit is the standard library's
        bad += [(m, node.value.id, node.attr) for node in ast.walk(ast.parse(p.read_text()))
                if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                and node.value.id in aliases and node.attr.startswith("_")
                and not node.attr.startswith("__")]
    assert not bad, bad


def test_every_module_is_of_a_readable_size():
    big = {m: n for m, p in MODULES.items() if (n := len(p.read_text().splitlines())) > MAX_LINES}
    assert not big, big


@pytest.mark.parametrize("pkg, allowed", [
    ("mcl.kernels", ("numpy", "numba", "math", "__future__", "mcl.kernels", "typing",
                     "collections", "dataclasses")),
])
def test_kernels_import_only_numpy_and_numba(pkg, allowed):
    bad = [(m, t) for m in MODULES if m.startswith(pkg) for t, _ in IMPORTS[m]
           if not t.startswith(allowed)]
    assert not bad, bad


def test_mirror_pre_does_not_import_the_localizer_or_io():
    bad = [(m, t) for m in MODULES if m.startswith("mirror_pre") for t, _ in IMPORTS[m]
           if t.startswith(("mcl.localizer", "mcl.filter", "mcl.io", "mcl.jobs", "mcl.cli",
                            "rosbags"))]
    assert not bad, bad


@pytest.mark.parametrize("dep, home", [
    ("rosbags", "mcl.io.rosbag"),
    ("cyclonedds", "mcl.ros2"),
    ("distributed", "mcl.batch"),
    ("dask", "mcl.batch"),
])
def test_transports_live_in_one_package(dep, home):
    users = sorted({m for m in MODULES for t, _ in IMPORTS[m]
                    if t == dep or t.startswith(dep + ".")})
    assert all(m.startswith(home) for m in users), users
