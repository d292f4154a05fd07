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


#: the most parameters a numba kernel takes: a kernel takes a few named bundles
#: (mirror_pre.bundles structrefs, the namedtuples of its module, small tuples such as a ray
#: (x, y, dx, dy, length)), not a row of positional buffers and options
MAX_KERNEL_PARAMS = 7
#: kernels that keep a longer signature, and why
LONG_KERNELS = {
    # the stage's per-scan calls from Python hand over the caller's arrays as they are: a
    # tuple of arrays costs more to dispatch than the arrays one by one (9 arrays 3.0 us a
    # call, 5 of them in a tuple 4.7 us, in a namedtuple 15 us; numba 0.6x, 2 loaded cores)
    "mirror_pre/folding.py:fold_beams": "per-scan entry from Python (out, folded, ends)",
    "mirror_pre/stage_inputs.py:scan_inputs": "per-scan entry from Python (the raw inputs)",
    # mcl/kernels: the localizer's kernels, being reworked under issue 17 (motion, resample,
    # estimate, the ray casts); listed here until that work lands
    "mcl/kernels/health.py:count_fitting": "issue 17",
    "mcl/kernels/segments.py:cast_world_ray": "issue 17",
    "mcl/kernels/segments.py:_cast_into": "issue 17",
    "mcl/kernels/segments.py:cast_world_rays": "issue 17",
    "mcl/kernels/segments.py:cast_world_rays_parallel": "issue 17",
    "mcl/kernels/segments.py:cast_beam": "issue 17",
    "mcl/kernels/sensor.py:beam_model_terms": "issue 17",
}


def _jitted(f: ast.FunctionDef) -> bool:
    for d in f.decorator_list:
        t = d.func if isinstance(d, ast.Call) else d
        if (t.attr if isinstance(t, ast.Attribute) else getattr(t, "id", "")) in (
                "njit", "jit", "vectorize", "guvectorize"):
            return True
    return False


def _params(f: ast.FunctionDef) -> list[str]:
    a = f.args
    return [x.arg for x in a.posonlyargs + a.args + a.kwonlyargs]


def _is_bundle_factory(path: Path, f: ast.FunctionDef) -> bool:
    """A structref's constructor in mirror_pre/bundles.py: one parameter per field, by
    definition (``return XNb(<its parameters, in order>)``)."""
    if path.name != "bundles.py" or len(f.body) != 1 or not isinstance(f.body[0], ast.Return):
        return False
    call = f.body[0].value
    return (isinstance(call, ast.Call) and isinstance(call.func, ast.Name)
            and call.func.id.endswith("Nb")
            and [getattr(x, "id", None) for x in call.args] == _params(f))


def _kernels():
    for pkg in ("mirror_pre", "mcl/kernels"):
        for p in sorted((ROOT / pkg).rglob("*.py")):
            for f in ast.walk(ast.parse(p.read_text())):
                if isinstance(f, ast.FunctionDef) and _jitted(f):
                    yield p, f


def test_numba_kernels_take_a_few_named_bundles():
    found = {f"{p.relative_to(ROOT).as_posix()}:{f.name}": len(_params(f))
             for p, f in _kernels() if not _is_bundle_factory(p, f)}
    assert len(found) > 150  # the kernels are found
    long_ = {k: n for k, n in found.items() if n > MAX_KERNEL_PARAMS}
    assert set(long_) <= set(LONG_KERNELS), sorted(set(long_) - set(LONG_KERNELS))
    stale = sorted(k for k in LONG_KERNELS if k not in long_)
    assert not stale, stale  # an allowed kernel that got shorter leaves the list


def test_no_numbered_option_slots():
    """Options travel as named fields (bundles, records), not as par[3] / ipar[14]."""
    bad = []
    for pkg in ("mirror_pre", "mcl/kernels"):
        for p in sorted((ROOT / pkg).rglob("*.py")):
            for node in ast.walk(ast.parse(p.read_text())):
                if (isinstance(node, ast.Subscript) and isinstance(node.value, ast.Name)
                        and node.value.id in ("par", "ipar", "opt", "opts", "tp", "o")
                        and isinstance(node.slice, ast.Constant)
                        and isinstance(node.slice.value, int) and node.slice.value != 0):
                    bad.append(f"{p.relative_to(ROOT)}:{node.lineno}")
    assert not bad, bad
