"""mcl.jitcache: numba's cache files of a package are dropped when one of its numba modules
changed (numba itself checks only a kernel's own file, not its callees'), and kept otherwise."""

from __future__ import annotations

import subprocess
import sys
import textwrap

from mcl.jitcache import STAMP, drop_stale


def _package(tmp_path):
    pkg = tmp_path / "pkg"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "sub" / "callee.py").write_text(textwrap.dedent("""
        import numba

        @numba.njit(cache=True)
        def g(x):
            return x + 1
    """))
    (pkg / "caller.py").write_text(textwrap.dedent("""
        import numba
        from .sub.callee import g

        @numba.njit(cache=True)
        def f(x):
            return g(x) * 2
    """))
    (pkg / "plain.py").write_text("X = 1\n")
    return pkg


def _run(tmp_path, code, env=None):
    import os

    e = {**os.environ, "PYTHONPATH": f"{tmp_path}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    e.update(env or {})
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env=e, timeout=300, check=True).stdout.strip()


def test_a_changed_callee_in_another_file_is_compiled_afresh(tmp_path):
    pkg = _package(tmp_path)
    call = ("import pathlib, mcl.jitcache as j, pkg; "
            "j.drop_stale(pathlib.Path(pkg.__file__).parent); "
            "from pkg.caller import f; print(f(1))")
    assert _run(tmp_path, call) == "4"
    assert list((pkg / "__pycache__").glob("*.nbi"))  # the caller's cache was written
    # the callee changes; the caller's file does not: numba alone would run the old g
    (pkg / "sub" / "callee.py").write_text((pkg / "sub" / "callee.py").read_text()
                                           .replace("x + 1", "x + 10"))
    stale = _run(tmp_path, "from pkg.caller import f; print(f(1))",
                 {"MCL_KEEP_JIT_CACHE": "1"})
    assert stale == "4"  # the gap this module closes, shown
    assert _run(tmp_path, call) == "22"


def test_the_cache_is_kept_while_the_numba_sources_are_unchanged(tmp_path):
    pkg = _package(tmp_path)
    (pkg / "__pycache__").mkdir()
    (pkg / "__pycache__" / "caller.f-5.py311.nbi").write_bytes(b"x")
    assert drop_stale(pkg) == 1  # no stamp yet: unknown provenance, dropped
    assert (pkg / "__pycache__" / STAMP).is_file()
    (pkg / "__pycache__" / "caller.f-5.py311.nbi").write_bytes(b"x")
    assert drop_stale(pkg) == 0
    (pkg / "plain.py").write_text("X = 2\n")  # no numba in it: no reason to recompile
    assert drop_stale(pkg) == 0
    (pkg / "sub" / "callee.py").write_text((pkg / "sub" / "callee.py").read_text() + "\n# \n")
    assert drop_stale(pkg) == 1


def test_numba_cache_dir_is_cleared_too(tmp_path, monkeypatch):
    pkg = _package(tmp_path)
    user = tmp_path / "cache"
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(user))
    mirror = user.joinpath(*pkg.resolve().parts[1:])
    mirror.mkdir(parents=True)
    (mirror / "caller.f-5.py311.nbc").write_bytes(b"x")
    assert drop_stale(pkg) == 1 and not list(mirror.glob("*.nbc"))


def test_it_never_raises_on_an_unwritable_or_missing_package(tmp_path):
    assert drop_stale(tmp_path / "nowhere") == 0
