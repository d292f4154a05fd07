"""Property-based tests (hypothesis, bounded examples, issue 11): whatever the input, the
CARMEN reader, the bag reader, the map and config loaders and the Localizer API either work
(finite, in-range results) or raise a typed error (mcl.errors.MclError); nothing else."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mcl.config import SECTIONS, Config, from_dict
from mcl.errors import MclError
from mcl.io import open_recording, write_rosbag
from mcl.maps import load_map
from mcl.types import OdomSample, Pose2D, Scan

FAST = settings(max_examples=30, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.function_scoped_fixture,
                                       HealthCheck.too_slow])

numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(10 ** 30), max_value=10 ** 30),
    st.sampled_from([0, 1, -1, 0.5, 1e300, -1e300, 1.7e308, 2 ** 63, 1e-300]),
)
values = st.one_of(numbers, st.booleans(), st.none(), st.text(max_size=8),
                   st.lists(numbers, max_size=4))


# ----------------------------------------------------------------------------------- config
@st.composite
def config_docs(draw):
    doc = {}
    for name, cls in SECTIONS.items():
        if draw(st.booleans()):
            keys = [f.name for f in cls.__dataclass_fields__.values()]
            chosen = draw(st.lists(st.sampled_from(keys), max_size=4, unique=True))
            doc[name] = {k: draw(values) for k in chosen}
    return doc


@FAST
@given(config_docs())
def test_config_loader_typed_or_in_range(doc):
    try:
        cfg = from_dict(doc)
    except MclError:
        return
    # whatever was accepted is finite and re-validates
    for sec in cfg.to_dict().values():
        for v in sec.values():
            if isinstance(v, float):
                assert math.isfinite(v)
    assert from_dict(cfg.to_dict()) == cfg
    assert cfg.particle_filter.random_seed >= 0


# ------------------------------------------------------------------------------------- maps
@st.composite
def pgm_files(draw):
    magic = draw(st.sampled_from([b"P5", b"P2", b"P6", b"P5", b""]))
    w = draw(st.one_of(st.integers(-2, 6), st.sampled_from([10 ** 6, 2 ** 63, 10 ** 20])))
    h = draw(st.one_of(st.integers(-2, 6), st.sampled_from([10 ** 6, 2 ** 64])))
    maxval = draw(st.one_of(st.integers(-1, 70000), st.sampled_from([255, 65535, 0])))
    header = magic + b"\n" + f"{w} {h}\n{maxval}\n".encode()
    if magic == b"P2":
        vals = draw(st.lists(st.one_of(st.integers(-5, 70000),
                                       st.sampled_from([2 ** 63, 10 ** 25])), max_size=40))
        body = " ".join(map(str, vals)).encode()
    else:
        body = draw(st.binary(max_size=80))
    if draw(st.booleans()):
        body = body[: draw(st.integers(0, max(len(body), 0)))]
    return header + body


@FAST
@given(pgm_files(), st.sampled_from([0, 1, 0.0, float("inf"), float("nan"), 2, "x"]),
       st.sampled_from(["trinary", "scale", "raw", "bogus"]))
def test_map_loader_typed_or_valid(tmp_path_factory, data, negate, mode):
    d = tmp_path_factory.mktemp("pgm")
    (d / "m.pgm").write_bytes(data)
    neg = {float("inf"): ".inf", 0.0: "0.0"}.get(negate, negate) \
        if not (isinstance(negate, float) and math.isnan(negate)) else ".nan"
    (d / "m.yaml").write_text(f"image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n"
                              f"negate: {neg}\nmode: {mode}\n")
    try:
        m = load_map(d / "m.yaml")
    except MclError:
        return
    assert m.data.dtype == np.int8 and m.data.ndim == 2 and m.data.size > 0
    assert ((m.data >= -1) & (m.data <= 100)).all()


# ----------------------------------------------------------------------------------- CARMEN
tokens = st.one_of(st.sampled_from(["FLASER", "ODOM", "ROBOTLASER1", "PARAM", "RLASER", "#"]),
                   st.integers(-3, 400).map(str), numbers.map(str), st.text(
                       alphabet="0123456789.-+eEnaif ", max_size=6))


@FAST
@given(st.lists(st.lists(tokens, max_size=30).map(" ".join), max_size=12))
def test_carmen_reader_typed_or_finite(tmp_path_factory, lines):
    d = tmp_path_factory.mktemp("clf")
    p = d / "log.clf"
    good = ("FLASER 5 1.0 1.0 1.0 1.0 1.0 0.0 0.0 0.0 0.0 0.0 0.0 {t} host {t}")
    body = [good.format(t=1.0)] + lines + [good.format(t=2.0)]
    p.write_text("\n".join(body) + "\n", encoding="latin-1", errors="replace")
    try:
        with open_recording(p) as rec:
            frames = list(rec.frames())
    except MclError:
        return
    for f in frames:
        assert math.isfinite(f.scan.stamp)
        if f.odom is not None:
            assert f.odom.is_finite()


# -------------------------------------------------------------------------------------- bags
def _small_bag(dirpath: Path, fmt: str) -> Path:
    rng = np.random.default_rng(0)
    scans = [Scan(stamp=10.0 + 0.1 * i, ranges=rng.uniform(0.2, 9.0, 30).astype(np.float32),
                  angle_min=-1.5, angle_increment=0.1, range_min=0.1, range_max=10.0)
             for i in range(8)]
    odom = [OdomSample(9.9 + 0.02 * j, Pose2D(0.01 * j, 0.0, 0.0)) for j in range(60)]
    return write_rosbag(dirpath / f"b_{fmt}" if fmt != "ros1" else dirpath / "b.bag", scans,
                        odom, None, fmt=fmt)


@pytest.fixture(scope="module")
def bag_bytes(tmp_path_factory):
    d = tmp_path_factory.mktemp("bags")
    out = {}
    for fmt in ("ros1", "mcap", "sqlite3"):
        p = _small_bag(d, fmt)
        f = p if p.is_file() else next(x for x in p.iterdir() if x.suffix in (".mcap", ".db3"))
        out[fmt] = (f.name, f.read_bytes(), (p / "metadata.yaml").read_bytes()
                    if p.is_dir() else None)
    return out


@FAST
@given(st.sampled_from(["ros1", "mcap", "sqlite3"]), st.floats(0.0, 1.0),
       st.lists(st.tuples(st.floats(0.0, 1.0), st.integers(0, 255)), max_size=6),
       st.booleans())
def test_bag_reader_typed_or_finite(tmp_path_factory, bag_bytes, fmt, cut, flips, meta):
    name, raw, metadata = bag_bytes[fmt]
    data = bytearray(raw[: max(int(len(raw) * cut), 0)])
    for where, value in flips:
        if data:
            data[min(int(where * len(data)), len(data) - 1)] = value
    d = tmp_path_factory.mktemp("fuzzbag")
    if fmt == "ros1":
        target = d / name
        target.write_bytes(bytes(data))
    else:
        target = d / "bag"
        target.mkdir()
        (target / name).write_bytes(bytes(data))
        if meta and metadata is not None:
            (target / "metadata.yaml").write_bytes(metadata)
    try:
        with open_recording(target) as rec:
            frames = list(rec.frames())
    except MclError:
        return
    for f in frames:
        assert math.isfinite(f.scan.stamp) and f.scan.n_beams > 0
        if f.odom is not None:
            assert f.odom.is_finite()


# --------------------------------------------------------------------------- Localizer API
@pytest.fixture(scope="module")
def localizer_parts(demo_map):
    cfg = Config().replace(particle_filter={"max_particles": 300, "min_particles": 100,
                                            "global_candidates": 2000,
                                            "recovery_candidates": 0})
    return demo_map, cfg


finite = st.floats(-100.0, 100.0, allow_nan=False)
any_float = st.one_of(st.floats(allow_nan=True, allow_infinity=True), finite)


@FAST
@given(st.lists(st.tuples(finite, finite, finite), min_size=1, max_size=5),
       st.lists(st.one_of(any_float, st.sampled_from([0.0, -1.0, 1e6])), min_size=0,
                max_size=50),
       any_float, any_float, any_float, st.tuples(any_float, any_float, any_float))
def test_localizer_api_typed_or_finite(localizer_parts, odoms, ranges, amin, inc, rmax,
                                       start):
    from mcl.localizer import Localizer

    omap, cfg = localizer_parts
    loc = Localizer(omap, cfg)
    try:
        loc.set_pose(Pose2D(*start))
    except MclError:
        loc.set_pose(Pose2D(5.0, 9.5, 0.0))
    for i, (x, y, yaw) in enumerate(odoms):
        try:
            with np.errstate(over="ignore"):
                r = np.asarray(ranges, dtype=np.float32)  # huge values become inf
            scan = Scan(stamp=1.0 + 0.1 * i, ranges=r,
                        angle_min=amin, angle_increment=inc, range_min=0.05, range_max=rmax)
        except MclError:
            scan = None
        try:
            est = loc.update(Pose2D(x, y, yaw), scan)
        except MclError:
            continue
        assert est.pose.is_finite()
        assert np.all(np.isfinite(loc.particles.poses))
