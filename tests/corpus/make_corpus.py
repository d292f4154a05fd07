"""The seeded corpus of hostile input files (issue 11), written into a folder.

``write_corpus(dir)`` writes every case and returns ``[(case name, kind, path, expected)]``:
``kind`` says which loader reads it (map, config, scene, effects, recording, tum); ``expected``
is ``"ok"`` or the error class name (mcl.errors) plus a fragment its message must hold. The
files are small; the large ones (a 9000 x 9000 PNG, a PGM claiming 10^10 pixels) are small
on disk by construction. ``python tests/corpus/make_corpus.py DIR`` writes them for a look.
"""

from __future__ import annotations

import struct
import sys
import zlib
from pathlib import Path

LATIN1 = "# B\xfcro, 2. Stock \xa9 Fa. M\xfcller\n".encode("latin-1")
OK_PGM = b"P5\n4 3\n255\n" + bytes([254, 254, 0, 205] * 3)


def _map_yaml(image: str, extra: str = "", resolution: str = "0.05",
              origin: str = "[0.0, 0.0, 0.0]") -> bytes:
    return (f"image: {image}\nresolution: {resolution}\norigin: {origin}\n"
            f"occupied_thresh: 0.65\nfree_thresh: 0.196\n{extra}").encode()


def _png_grey(width: int, height: int, value: int = 254, data: bool = True) -> bytes:
    """An 8-bit grey PNG of one value (about 99 kB at 9000 x 9000); ``data=False``: only the
    header declares the size (a decompression bomb is refused before its data is read)."""
    def chunk(tag: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + tag + data + struct.pack(
            ">I", zlib.crc32(tag + data) & 0xFFFFFFFF)

    row = b"\x00" + bytes([value]) * width
    body = zlib.compress(row * height, 1) if data else zlib.compress(row[:100])
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", body)
            + chunk(b"IEND", b""))


def _deep(n: int) -> bytes:
    return ("particle_filter: " + "[" * n + "]" * n + "\n").encode()


def write_corpus(root: str | Path) -> list[tuple[str, str, Path, str]]:
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    cases: list[tuple[str, str, Path, str]] = []

    def put(name: str, kind: str, data: bytes, expected: str, files: dict | None = None):
        p = root / name
        p.write_bytes(data)
        for fname, fdata in (files or {}).items():
            (root / fname).write_bytes(fdata)
        cases.append((name, kind, p, expected))

    # -- class 2: not UTF-8 (decoded as Latin-1: the comment is harmless)
    (root / "ok.pgm").write_bytes(OK_PGM)
    put("latin1_map.yaml", "map", LATIN1 + _map_yaml("ok.pgm"), "ok")
    put("latin1_config.yaml", "config", LATIN1 + b"particle_filter:\n  max_particles: 800\n",
        "ok")
    put("latin1_nav2.yaml", "config",
        b"amcl:\n  ros__parameters:\n    " + LATIN1 + b"    max_particles: 900\n", "ok")
    put("binary_config.yaml", "config", b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR",
        "ConfigError:binary")
    put("utf16_config.yaml", "config", "particle_filter: {}\n".encode("utf-16"),
        "ConfigError:binary")
    # -- class 3: nesting
    put("deep_config.yaml", "config", _deep(5000), "ConfigError:nested deeper")
    put("deep_map.yaml", "map", b"image: ok.pgm\nresolution: 0.05\norigin: " + b"[" * 3000
        + b"]" * 3000 + b"\n", "MapError:nested deeper")
    put("deep_block.yaml", "config",
        b"a:\n" + b"".join(b" " * i + b"b:\n" for i in range(1, 200)), "ConfigError:nested")
    put("alias_bomb.yaml", "config",
        b"a: &a [x, x, x, x, x, x, x, x, x]\n" + b"".join(
            f"{c}: &{c} [{', '.join(['*' + p] * 9)}]\n".encode()
            for p, c in zip("abcdefgh", "bcdefghi")), "ConfigError:alias bomb")
    put("list_config.yaml", "config", b"- 1\n- 2\n", "ConfigError:mapping")
    put("int_keys.yaml", "config", b"particle_filter:\n  1: 2\n  max_particles: 700\n",
        "ConfigError:unknown key")
    # -- class 4: PGM oddities
    pgms = {
        "p2_overflow": (b"P2\n2 1\n255\n1 " + b"9" * 30 + b"\n", "maxval"),
        "p2_2pow63": (b"P2\n2 1\n65535\n0 9223372036854775808\n", "maxval"),
        "p2_negative": (b"P2\n2 1\n255\n1 -5\n", "negative"),
        "p2_above_maxval": (b"P2\n2 1\n100\n1 200\n", "maxval"),
        "p5_above_maxval": (b"P5\n2 1\n100\n\x01\xff", "maxval"),
        "p5_maxval0": (b"P5\n2 1\n0\n\x01\xff", "maxval"),
        "p5_maxval_70000": (b"P5\n2 1\n70000\n\x01\xff\x00\x00", "maxval"),
        "p5_huge_dims": (b"P5\n100000 100000\n255\n\x01\xff", "truncated"),
        "p5_dims_overflow": (b"P5\n" + b"9" * 19 + b" 9\n255\n\x01", "truncated"),
        "p5_truncated": (OK_PGM[:-3], "truncated"),
        "p5_16bit_above": (b"P5\n2 1\n1000\n\x00\x00\xff\xff", "maxval"),
        "p5_empty": (b"", "PGM"),
        "p5_header_only": (b"P5\n4", "PGM"),
        "p5_signed_dims": (b"P5\n-4 3\n255\n" + bytes(12), "header"),
        "p6_colour": (b"P6\n1 1\n255\n\x00\x00\x00", "not a PGM"),
    }
    for name, (data, frag) in pgms.items():
        put(f"{name}.yaml", "map", _map_yaml(f"{name}.pgm"), f"MapError:{frag}",
            {f"{name}.pgm": data})
    (root / "p5_16bit_ok.pgm").write_bytes(b"P5\n2 1\n65535\n\x00\x00\xff\xff")
    put("p5_16bit_ok.yaml", "map", _map_yaml("p5_16bit_ok.pgm"), "ok")
    (root / "image_dir.pgm").mkdir(exist_ok=True)
    put("image_is_dir.yaml", "map", _map_yaml("image_dir.pgm"), "MapError:directory")
    (root / "image_dir.png").mkdir(exist_ok=True)
    put("png_is_dir.yaml", "map", _map_yaml("image_dir.png"), "MapError:directory")
    for name, extra, frag in [("negate_inf", "negate: .inf\n", "negate"),
                              ("negate_nan", "negate: .nan\n", "negate"),
                              ("negate_2", "negate: 2\n", "negate"),
                              ("negate_text", "negate: maybe\n", "negate")]:
        put(f"{name}.yaml", "map", _map_yaml("ok.pgm", extra), f"MapError:{frag}")
    put("resolution_inf.yaml", "map", _map_yaml("ok.pgm", resolution=".inf"),
        "MapError:resolution")
    put("resolution_huge_int.yaml", "map", _map_yaml("ok.pgm", resolution="1" + "0" * 400),
        "MapError:resolution")
    put("resolution_tiny.yaml", "map", _map_yaml("ok.pgm", resolution="1e-300"),
        "MapError:resolution")
    put("origin_huge.yaml", "map", _map_yaml("ok.pgm", origin="[1.0e300, 0, 0]"),
        "MapError:origin")
    put("origin_text.yaml", "map", _map_yaml("ok.pgm", origin="[a, b, c]"), "MapError:origin")
    put("image_number.yaml", "map", b"image: 5\nresolution: 0.05\norigin: [0, 0, 0]\n",
        "MapError:image")
    # -- class 9: PNG sizes
    (root / "big.png").write_bytes(_png_grey(9000, 9000))
    put("big_png.yaml", "map", _map_yaml("big.png"), "ok")
    (root / "bomb.png").write_bytes(_png_grey(30000, 30000, data=False))
    put("bomb_png.yaml", "map", _map_yaml("bomb.png"), "MapError:too large")
    # -- class 5-7: config values
    configs = {
        "seed_minus1": ("particle_filter: {random_seed: -1}\n", "ok"),
        "nav2_seed_minus1": ("amcl:\n  ros__parameters:\n    random_seed: -1\n", "ok"),
        "max_particles_1e9": ("particle_filter: {max_particles: 1000000000}\n",
                              "ConfigError:max_particles"),
        "max_particles_1e12": ("particle_filter: {max_particles: 1000000000000}\n",
                               "ConfigError:memory"),
        "global_candidates_1e9": ("particle_filter: {global_candidates: 1000000000}\n",
                                  "ConfigError:global_candidates"),
        "recovery_candidates_1e9": ("particle_filter: {recovery_candidates: 1000000000}\n",
                                    "ConfigError:recovery_candidates"),
        "sigma_hit_1e300": ("laser: {sigma_hit: 1.0e300}\n", "ConfigError:sigma_hit"),
        "initial_cov_max": ("particle_filter: {initial_cov_xx: 1.7e308}\n",
                            "ConfigError:initial_cov_xx"),
        "slip_xy_1e300": ("motion: {slip_xy: 1.0e300}\n", "ConfigError:slip_xy"),
        "slip_yaw_1e300": ("motion: {slip_yaw: 1.0e300}\n", "ConfigError:slip_yaw"),
        "alpha_huge_int": ("motion: {alpha1: " + "9" * 400 + "}\n", "ConfigError:alpha1"),
        "z_hit_inf": ("laser: {z_hit: .inf}\n", "ConfigError:z_hit"),
        "laser_pose_huge": ("recording: {laser_pose: [1.0e300, 0, 0]}\n",
                            "ConfigError:laser_pose"),
        "max_odom_gap_1e300": ("recording: {max_odom_gap: 1.0e300}\n",
                               "ConfigError:max_odom_gap"),
        "seed_text": ("particle_filter: {random_seed: abc}\n", "ConfigError:random_seed"),
        "seed_float": ("particle_filter: {random_seed: 1.5}\n", "ConfigError:random_seed"),
        "yaml12_float": ("laser: {sigma_hit: 5e-2}\nmotion: {alpha1: 1E-1}\n", "ok"),
    }
    for name, (text, exp) in configs.items():
        put(f"{name}.yaml", "config", text.encode(), exp)
    # -- scenes and effects profiles (the simulator's loaders)
    put("latin1_effects.yaml", "effects", LATIN1 + b"effects: {}\n", "ok")
    put("deep_effects.yaml", "effects", b"effects: " + b"[" * 4000 + b"]" * 4000 + b"\n",
        "ConfigError:nested")
    put("latin1_scene.yaml", "scene", LATIN1 + b"map: ok_map.yaml\nroute: {waypoints: "
        b"[[0.1, 0.1], [0.15, 0.1]]}\n", "ok")
    put("scene_seed_text.yaml", "scene", b"map: ok_map.yaml\nseed: abc\nroute: {waypoints: "
        b"[[0.1, 0.1], [0.15, 0.1]]}\n", "ConfigError:seed")
    put("deep_scene.yaml", "scene", b"route: " + b"[" * 4000 + b"]" * 4000 + b"\n",
        "ConfigError:nested")
    (root / "ok_map.yaml").write_bytes(_map_yaml("ok.pgm"))
    return cases


if __name__ == "__main__":
    for name, kind, _path, exp in write_corpus(sys.argv[1] if len(sys.argv) > 1 else "corpus"):
        print(f"{kind:9s} {name:32s} {exp}")
