"""Golden runs for a behaviour-preserving restructuring (issue 16, the mcl part): the same
commands through the CLI on two source trees, outputs compared bit for bit.

    python benchmarks/golden_layout.py record --tree /path/to/base  --out /tmp/golden_base
    python benchmarks/golden_layout.py record --tree .              --out /tmp/golden_new
    python benchmarks/golden_layout.py compare /tmp/golden_base /tmp/golden_new

``record`` runs, with ``PYTHONPATH=TREE`` (so any checkout, before or after the change):

* ``mcl simulate`` of every scene in TREE/configs/scenes (each scene's own seed): the bag
  files, ``truth.tum`` and every array of ``beams.npz``;
* ``mcl diagnose --poses truth.tum`` of short control-corridor recordings, each with one effect
  concealed (the way tests/diagnosis/conftest.py makes them) and one with a mirror and a glass
  pane the map lacks: ``diagnosis.json`` (less ``wall_s`` and the output paths), ``profile.yaml``,
  ``report.md`` and every figure.

A base tree is any checkout of the commit before the change, e.g. ``git archive BASE | tar -x
-C /tmp/base``. It writes OUT/manifest.json (a SHA-256 per output; the outputs themselves
stay in OUT, outside git). ``compare`` lists every entry that differs and exits 1 if any does.
"""

from __future__ import annotations

import argparse
import hashlib
import io
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import yaml

SHORT_ROUTE = [[1.0, 1.2], [6.0, 1.2], [6.0, 0.7], [9.0, 0.7]]
PROFILES = {
    "latency": {"latency": {"delay_s": 0.03}},
    "range_bias": {"range_bias": {"scale": 1.008, "offset_m": 0.03}, "noise": {"sigma_m": 0.03}},
    "mount_offset": {"mount_offset": {"x_m": 0.04, "y_m": -0.03, "yaw_rad": 0.02}},
    "raydrop": {"raydrop": {"incidence_deg": 60.0, "width_deg": 4.0}},
    "clutter": {"mixed_pixels": {"beam_width_rad": 0.007}, "noise": {"sigma_m": 0.02},
                "unmapped_objects": {"persistent": False, "speed": 0.8, "people": [
                    {"path": [[11.0, 1.6], [14.0, 1.6]], "radius": 0.25},
                    {"position": [8.0, 1.8], "radius": 0.3}]}},
}
MIRROR = [7.0, 2.4, 8.5, 2.4]
GLASS = [4.0, 0.0, 5.0, 0.0]
#: keys of diagnosis.json that legitimately differ between runs (timing, output locations)
VOLATILE = {"wall_s", "recording", "map", "poses", "out", "figures", "files", "scene", "beams",
            "profile", "poses_source"}


def sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def mcl(tree: Path, *args: str) -> None:
    env = dict(os.environ, PYTHONPATH=str(tree))
    cmd = [sys.executable, "-c", "import sys; from mcl.cli import main; sys.exit(main())",
           *args, "--quiet"]
    subprocess.run(cmd, check=True, env=env, cwd=tree)


def strip(doc):
    if isinstance(doc, dict):
        return {k: strip(v) for k, v in doc.items() if k not in VOLATILE}
    if isinstance(doc, list):
        return [strip(v) for v in doc]
    return doc


def hash_sim(sim: Path, key: str, manifest: dict) -> None:
    for f in sorted(sim.rglob("*")):
        if not f.is_file():
            continue
        rel = f.relative_to(sim).as_posix()
        if f.suffix == ".npz":
            with np.load(f) as z:
                for name in sorted(z.files):
                    a = z[name]
                    buf = io.BytesIO()
                    np.save(buf, a, allow_pickle=False)
                    manifest[f"{key}/{rel}:{name}"] = sha(buf.getvalue())
        elif f.name == "truth.json":
            doc = json.loads(f.read_text())
            manifest[f"{key}/{rel}"] = sha(json.dumps(strip(doc), sort_keys=True).encode())
        elif f.name == "metadata.yaml":
            # rosbag2 metadata: the paths are relative, the content is deterministic
            manifest[f"{key}/{rel}"] = sha(f.read_bytes())
        else:
            manifest[f"{key}/{rel}"] = sha(f.read_bytes())


def short_scene(tree: Path, tmp: Path, specular: bool = False) -> Path:
    doc = yaml.safe_load((tree / "configs/scenes/control.yaml").read_text())
    doc["map"] = str(tree / "maps/control.yaml")
    doc["route"]["waypoints"] = SHORT_ROUTE
    if specular:
        w = doc["world"]
        first = w["walls"][0]
        w["walls"][0] = first[:-2] + MIRROR[:2]
        w["walls"].append(MIRROR[2:] + first[-2:])
        w["mirrors"] = [MIRROR]
        w["glass"] = [{"p1": GLASS[:2], "p2": GLASS[2:], "transmission": 0.6}]
    tmp.mkdir(parents=True, exist_ok=True)
    path = tmp / "scene.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def record(tree: Path, out: Path, only: str | None) -> None:
    tree, out = tree.resolve(), out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    times: dict = {}
    for scene in sorted((tree / "configs/scenes").glob("*.yaml")):
        if only and only not in scene.stem:
            continue
        sim = out / "sim" / scene.stem
        t0 = time.perf_counter()
        mcl(tree, "simulate", str(scene), "--out", str(sim), "--overwrite")
        times[f"sim/{scene.stem}"] = time.perf_counter() - t0
    cases = {name: {"effects": p} for name, p in PROFILES.items()}
    cases["specular"] = None
    for name, prof in cases.items():
        if only and only not in name:
            continue
        case = out / "diag" / name
        scene = short_scene(tree, case, specular=prof is None)
        args = ["simulate", str(scene), "--out", str(case / "sim"), "--overwrite"]
        if prof is not None:
            (case / "profile_in.yaml").write_text(yaml.safe_dump(prof))
            args += ["--effects", str(case / "profile_in.yaml")]
        t0 = time.perf_counter()
        mcl(tree, *args)
        mcl(tree, "diagnose", str(case / "sim/recording"), "--map",
            str(tree / "maps/control.yaml"), "--out", str(case / "diag"), "--poses",
            str(case / "sim/truth.tum"))
        times[f"diag/{name}"] = time.perf_counter() - t0
        doc = json.loads((case / "diag/diagnosis.json").read_text())
        print(f"{name}: {[f['effect'] for f in doc['findings']]}", flush=True)
    (out / "times.json").write_text(json.dumps(times, indent=1))
    rehash(tree, out)


def rehash(tree: Path, out: Path) -> None:
    """OUT/manifest.json from the outputs in OUT (paths of TREE and OUT masked)."""
    tree, out = tree.resolve(), out.resolve()
    manifest: dict = {}
    for sim in sorted((out / "sim").glob("*")):
        hash_sim(sim, f"sim/{sim.name}", manifest)
    for case in sorted((out / "diag").glob("*")):
        hash_sim(case / "sim", f"diag/{case.name}/sim", manifest)
        doc = json.loads((case / "diag/diagnosis.json").read_text())
        manifest[f"diag/{case.name}/diagnosis.json"] = sha(
            json.dumps(strip(doc), sort_keys=True).encode())
        for f in ("profile.yaml", "report.md"):
            text = (case / "diag" / f).read_text().replace(str(case), "<case>")
            manifest[f"diag/{case.name}/{f}"] = sha(text.replace(str(tree), "<tree>").encode())
        for png in sorted((case / "diag").glob("*.png")):  # the figures (Agg is deterministic)
            manifest[f"diag/{case.name}/{png.name}"] = sha(png.read_bytes())
    (out / "manifest.json").write_text(json.dumps(manifest, indent=1, sort_keys=True))
    print(f"{len(manifest)} outputs -> {out / 'manifest.json'}")


def compare(a: Path, b: Path) -> int:
    ma = json.loads((a / "manifest.json").read_text())
    mb = json.loads((b / "manifest.json").read_text())
    bad = 0
    for key in sorted(set(ma) | set(mb)):
        if ma.get(key) != mb.get(key):
            bad += 1
            print(f"DIFFERS  {key}  ({'missing' if key not in ma or key not in mb else 'hash'})")
    print(f"{len(set(ma) | set(mb))} outputs compared, {bad} differ")
    return 1 if bad else 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("record")
    r.add_argument("--tree", type=Path, required=True, help="source tree to run")
    r.add_argument("--out", type=Path, required=True)
    r.add_argument("--only", help="run only the scenes / cases whose name contains this")
    h = sub.add_parser("rehash", help="the manifest again from the outputs already in OUT")
    h.add_argument("--tree", type=Path, required=True)
    h.add_argument("--out", type=Path, required=True)
    c = sub.add_parser("compare")
    c.add_argument("a", type=Path)
    c.add_argument("b", type=Path)
    args = ap.parse_args()
    if args.cmd == "record":
        record(args.tree, args.out, args.only)
        return 0
    if args.cmd == "rehash":
        rehash(args.tree, args.out)
        return 0
    return compare(args.a, args.b)


if __name__ == "__main__":
    sys.exit(main())
