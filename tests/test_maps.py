"""Tests of mcl.maps: map_server semantics (nav2_map_server map_io), image formats, geometry
and errors."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from mcl.errors import MapError, PoseError
from mcl.maps import FREE, OCCUPIED, UNKNOWN, OccupancyMap, load_map, save_map


# -- helpers ------------------------------------------------------------------------------
def write_p5(path: Path, img: np.ndarray, maxval: int = 255, comment: bool = True) -> Path:
    h, w = img.shape
    head = "P5\n" + ("# a comment line\n" if comment else "") + f"{w} {h}\n{maxval}\n"
    data = img.astype(">u2" if maxval > 255 else np.uint8).tobytes()
    path.write_bytes(head.encode() + data)
    return path


def write_p2(path: Path, img: np.ndarray, maxval: int = 255) -> Path:
    h, w = img.shape
    rows = "\n".join(" ".join(str(int(v)) for v in row) for row in img)
    path.write_text(f"P2\n# CREATOR: test\n{w} {h}\n# another comment\n{maxval}\n{rows}\n")
    return path


def write_yaml(path: Path, image: str, **kw) -> Path:
    doc = {"image": image, "resolution": 0.05, "origin": "[0.0, 0.0, 0.0]", "negate": 0,
           "occupied_thresh": 0.65, "free_thresh": 0.196}
    doc.update(kw)
    path.write_text("".join(f"{k}: {v}\n" for k, v in doc.items() if v is not None))
    return path


def ref_trinary(grey: np.ndarray, occ=0.65, free=0.196, negate=False) -> np.ndarray:
    """map_server trinary on an image (row 0 top), returned with row 0 at the bottom."""
    out = np.full(grey.shape, UNKNOWN, dtype=np.int8)
    for (r, c), v in np.ndenumerate(grey):
        p = v / 255.0 if negate else (255.0 - v) / 255.0
        if p > occ:
            out[r, c] = OCCUPIED
        elif p < free:
            out[r, c] = FREE
    return out[::-1]


ALL_GREYS = np.arange(256, dtype=np.uint8).reshape(16, 16)


# -- trinary / scale / raw ----------------------------------------------------------------
@pytest.mark.parametrize("negate", [0, 1])
def test_trinary_all_grey_values(tmp_path, negate):
    write_p5(tmp_path / "m.pgm", ALL_GREYS)
    m = load_map(write_yaml(tmp_path / "m.yaml", "m.pgm", negate=negate))
    np.testing.assert_array_equal(m.data, ref_trinary(ALL_GREYS, negate=bool(negate)))
    # the classic map_server greys: 0 occupied, 254 free, 205 unknown (p = 0.19608 > 0.196)
    grid = m.data[::-1]  # back to image rows
    if not negate:
        assert grid[0, 0] == OCCUPIED and grid[15, 14] == FREE and grid[12, 13] == UNKNOWN
    else:
        assert grid[0, 0] == FREE and grid[15, 15] == OCCUPIED


def test_trinary_thresholds_are_strict(tmp_path):
    # p exactly at a threshold is unknown: occupied needs p > occupied_thresh, free p < free
    occ = (255 - 89) / 255
    free = (255 - 230) / 255
    img = np.array([[88, 89, 90, 229, 230, 231]], dtype=np.uint8)
    write_p5(tmp_path / "m.pgm", img)
    m = load_map(write_yaml(tmp_path / "m.yaml", "m.pgm", occupied_thresh=repr(occ),
                            free_thresh=repr(free)))
    np.testing.assert_array_equal(m.data[0], [OCCUPIED, UNKNOWN, UNKNOWN, UNKNOWN, UNKNOWN,
                                              FREE])


def test_scale_mode(tmp_path):
    write_p5(tmp_path / "m.pgm", ALL_GREYS)
    m = load_map(write_yaml(tmp_path / "m.yaml", "m.pgm", mode="scale"))
    grid = m.data[::-1].ravel().astype(int)
    p = (255.0 - np.arange(256)) / 255.0
    np.testing.assert_array_equal(grid[p > 0.65], OCCUPIED)
    np.testing.assert_array_equal(grid[p < 0.196], FREE)
    mid = (p >= 0.196) & (p <= 0.65)
    assert np.all((grid[mid] >= 0) & (grid[mid] <= 100))
    assert np.all(np.diff(grid[mid][::-1]) >= 0)  # grows with p
    # the localizer treats in-between values as unknown: neither free nor occupied
    inter = (m.data > 0) & (m.data < 100)
    assert inter.any()
    assert not (m.free & inter).any() and not (m.occupied & inter).any()


def test_scale_mode_matches_nav2_map_io(tmp_path):
    write_p5(tmp_path / "m.pgm", ALL_GREYS)
    m = load_map(write_yaml(tmp_path / "m.yaml", "m.pgm", mode="scale"))
    grid = m.data[::-1].ravel().astype(int)
    p = (255.0 - np.arange(256)) / 255.0
    mid = (p >= 0.196) & (p <= 0.65)
    expected = np.rint((p[mid] - 0.196) / (0.65 - 0.196) * 100.0)
    np.testing.assert_array_equal(grid[mid], expected)


def test_raw_mode(tmp_path):
    for negate in (0, 1):  # raw ignores negate (nav2: round(shade * 255))
        write_p5(tmp_path / "m.pgm", ALL_GREYS)
        m = load_map(write_yaml(tmp_path / "m.yaml", "m.pgm", mode="raw", negate=negate))
        grid = m.data[::-1].ravel().astype(int)
        np.testing.assert_array_equal(grid[:101], np.arange(101))
        np.testing.assert_array_equal(grid[101:], UNKNOWN)


def test_mode_is_case_insensitive_and_checked(tmp_path):
    write_p5(tmp_path / "m.pgm", ALL_GREYS)
    load_map(write_yaml(tmp_path / "m.yaml", "m.pgm", mode="Trinary"))
    with pytest.raises(MapError, match="trinary, scale, raw"):
        load_map(write_yaml(tmp_path / "m.yaml", "m.pgm", mode="binary"))


# -- geometry -----------------------------------------------------------------------------
def test_image_row_zero_is_the_top(tmp_path):
    img = np.full((4, 6), 254, dtype=np.uint8)
    img[0, 0] = 0  # top-left pixel occupied
    img[3, 5] = 205  # bottom-right unknown
    write_p5(tmp_path / "m.pgm", img)
    m = load_map(write_yaml(tmp_path / "m.yaml", "m.pgm", resolution=0.5,
                            origin="[-1.0, 2.0, 0.0]"))
    assert m.data.shape == (4, 6) and m.height == 4 and m.width == 6
    assert m.data[3, 0] == OCCUPIED and m.data[0, 5] == UNKNOWN
    assert m.occupied.sum() == 1 and m.unknown.sum() == 1
    # top-left cell of the image spans x in [-1, -0.5), y in [3.5, 4.0)
    assert m.cell_of(-0.75, 3.75) == (0, 3)
    with pytest.raises(PoseError, match="occupied"):
        m.check_pose(-0.9, 3.9)
    m.check_pose(-0.75, 2.25)  # free: no error


def test_origin_is_the_lower_left_corner_of_the_lower_left_cell():
    data = np.zeros((5, 8), dtype=np.int8)
    m = OccupancyMap(data, 0.25, origin=(-3.0, 2.0, 0.0))
    assert m.cell_of(-3.0, 2.0) == (0, 0)
    assert m.cell_of(-3.0 + 0.24, 2.0 + 0.24) == (0, 0)
    assert m.cell_of(-3.0 + 0.25, 2.0) == (1, 0)
    assert m.cell_of(-3.0 + 8 * 0.25 - 1e-9, 2.0 + 5 * 0.25 - 1e-9) == (7, 4)
    assert m.cell_of(-3.0 + 8 * 0.25, 2.0) is None
    assert m.cell_of(-3.0 - 1e-9, 2.5) is None
    assert m.cell_of(-2.0, 2.0 - 1e-9) is None
    np.testing.assert_allclose(m.world_to_grid(np.array([[-3.0, 2.0], [-2.5, 3.0]])),
                               [[0.0, 0.0], [2.0, 4.0]])
    np.testing.assert_allclose(m.free_cell_centres()[0], [-3.0 + 0.125, 2.0 + 0.125])
    assert m.extent() == (-3.0, -1.0, 2.0, 3.25)


def test_origin_yaw_rotates_the_grid():
    m = OccupancyMap(np.zeros((4, 4), dtype=np.int8), 0.5, origin=(1.0, 2.0, math.pi / 2))
    # the grid's x axis points along the map's +y
    np.testing.assert_allclose(m.world_to_grid(np.array([1.0, 3.0])), [2.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(m.world_to_grid(np.array([0.0, 2.0])), [0.0, 2.0], atol=1e-12)
    rng = np.random.default_rng(0)
    g = rng.uniform(0, 4, size=(50, 2))
    np.testing.assert_allclose(m.world_to_grid(m.grid_to_world(g)), g, atol=1e-12)


def test_check_pose_errors():
    data = np.zeros((4, 4), dtype=np.int8)
    data[1, 2] = OCCUPIED
    data[0, 0] = UNKNOWN
    m = OccupancyMap(data, 1.0, origin=(0.0, 0.0, 0.0))
    with pytest.raises(PoseError, match="outside"):
        m.check_pose(4.5, 1.0)
    with pytest.raises(PoseError, match="outside"):
        m.check_pose(-0.01, 1.0)
    with pytest.raises(PoseError, match="occupied"):
        m.check_pose(2.5, 1.5)
    with pytest.raises(PoseError, match="finite"):
        m.check_pose(math.nan, 1.0)
    m.check_pose(0.5, 0.5)  # unknown is not rejected
    m.check_pose(3.5, 3.5)


def test_occupancy_map_constructor_errors():
    with pytest.raises(MapError):
        OccupancyMap(np.zeros(5, dtype=np.int8), 0.05)
    with pytest.raises(MapError):
        OccupancyMap(np.zeros((0, 3), dtype=np.int8), 0.05)
    for res in (0.0, -0.1, math.nan, math.inf):
        with pytest.raises(MapError, match="resolution"):
            OccupancyMap(np.zeros((2, 2), dtype=np.int8), res)
    with pytest.raises(MapError, match="origin"):
        OccupancyMap(np.zeros((2, 2), dtype=np.int8), 0.05, origin=(0.0, math.nan, 0.0))


# -- image formats ------------------------------------------------------------------------
def _expected_small():
    img = np.array([[0, 254, 205, 128], [254, 254, 0, 255], [230, 10, 205, 190]], np.uint8)
    return img, ref_trinary(img)


def test_pgm_p5_8bit_without_comment(tmp_path):
    img, expected = _expected_small()
    write_p5(tmp_path / "m.pgm", img, comment=False)
    np.testing.assert_array_equal(load_map(write_yaml(tmp_path / "m.yaml", "m.pgm")).data,
                                  expected)


def test_pgm_p5_16bit(tmp_path):
    img, expected = _expected_small()
    img16 = img.astype(np.uint16) * 257  # same shade on a 0..65535 scale
    write_p5(tmp_path / "m.pgm", img16, maxval=65535)
    np.testing.assert_array_equal(load_map(write_yaml(tmp_path / "m.yaml", "m.pgm")).data,
                                  expected)


def test_pgm_p2_ascii_with_comments_and_maxval(tmp_path):
    img, expected = _expected_small()
    write_p2(tmp_path / "m.pgm", img)
    np.testing.assert_array_equal(load_map(write_yaml(tmp_path / "m.yaml", "m.pgm")).data,
                                  expected)
    # maxval 15: 15 white (free), 0 black (occupied), 8 -> p = 7/15 unknown
    write_p2(tmp_path / "s.pgm", np.array([[0, 15, 8]]), maxval=15)
    m = load_map(write_yaml(tmp_path / "s.yaml", "s.pgm"))
    np.testing.assert_array_equal(m.data, [[OCCUPIED, FREE, UNKNOWN]])


def test_png_grey_rgb_16bit(tmp_path):
    img, expected = _expected_small()
    Image.fromarray(img, mode="L").save(tmp_path / "g.png")
    np.testing.assert_array_equal(load_map(write_yaml(tmp_path / "g.yaml", "g.png")).data,
                                  expected)
    rgb = np.stack([img, img, img], axis=-1)
    Image.fromarray(rgb, mode="RGB").save(tmp_path / "c.png")
    np.testing.assert_array_equal(load_map(write_yaml(tmp_path / "c.yaml", "c.png")).data,
                                  expected)
    # colour: channels are averaged: (0 + 0 + 255) / 3 = 85 -> p = 0.667 > 0.65 occupied;
    # (255 + 255 + 0) / 3 = 170 -> p = 0.333 unknown
    colour = np.array([[[0, 0, 255], [255, 255, 0], [254, 254, 254]]], dtype=np.uint8)
    Image.fromarray(colour, mode="RGB").save(tmp_path / "k.png")
    m = load_map(write_yaml(tmp_path / "k.yaml", "k.png"))
    np.testing.assert_array_equal(m.data, [[OCCUPIED, UNKNOWN, FREE]])
    Image.fromarray(img.astype(np.uint16) * 257).save(tmp_path / "w.png")
    np.testing.assert_array_equal(load_map(write_yaml(tmp_path / "w.yaml", "w.png")).data,
                                  expected)


@pytest.mark.parametrize("mode", ["trinary", "scale"])
def test_png_alpha_zero_is_unknown(tmp_path, mode):
    img, expected = _expected_small()
    alpha = np.full(img.shape, 255, dtype=np.uint8)
    alpha[0, 0] = alpha[1, 1] = alpha[2, 3] = 0
    rgba = np.dstack([img, img, img, alpha])
    Image.fromarray(rgba, mode="RGBA").save(tmp_path / "a.png")
    m = load_map(write_yaml(tmp_path / "a.yaml", "a.png", mode=mode))
    grid = m.data[::-1]
    assert grid[0, 0] == grid[1, 1] == grid[2, 3] == UNKNOWN
    if mode == "trinary":
        exp = expected[::-1].copy()
        exp[alpha == 0] = UNKNOWN
        np.testing.assert_array_equal(grid, exp)
    # grey + alpha ("LA") too
    Image.fromarray(np.dstack([img, alpha]), mode="LA").save(tmp_path / "la.png")
    m2 = load_map(write_yaml(tmp_path / "la.yaml", "la.png", mode=mode))
    np.testing.assert_array_equal(m2.data, m.data)


def test_absolute_image_path(tmp_path):
    img, expected = _expected_small()
    (tmp_path / "img").mkdir()
    (tmp_path / "cfg").mkdir()
    pgm = write_p5(tmp_path / "img" / "m.pgm", img)
    m = load_map(write_yaml(tmp_path / "cfg" / "m.yaml", str(pgm)))
    np.testing.assert_array_equal(m.data, expected)
    assert m.source.endswith("m.yaml")


# -- save / load --------------------------------------------------------------------------
def _random_trinary(seed, shape=(37, 53)):
    rng = np.random.default_rng(seed)
    return rng.choice(np.array([UNKNOWN, FREE, OCCUPIED], dtype=np.int8), size=shape)


def test_save_load_roundtrip(tmp_path):
    data = _random_trinary(4)
    m = OccupancyMap(data, 0.05, origin=(-12.5, 3.25, 0.5))
    path = save_map(m, tmp_path / "out.yaml")
    assert path.exists() and (tmp_path / "out.pgm").exists()
    m2 = load_map(path)
    np.testing.assert_array_equal(m2.data, data)
    assert m2.resolution == 0.05 and m2.origin == (-12.5, 3.25, 0.5)
    assert (m2.occupied_thresh, m2.free_thresh) == (0.65, 0.196)
    # the PGM is the map_server trinary convention, row 0 at the top
    raw = (tmp_path / "out.pgm").read_bytes()
    pix = np.frombuffer(raw[-data.size:], dtype=np.uint8).reshape(data.shape)[::-1]
    assert set(np.unique(pix).tolist()) <= {0, 205, 254}
    np.testing.assert_array_equal(pix == 0, data == OCCUPIED)
    np.testing.assert_array_equal(pix == 254, data == FREE)
    # a second roundtrip is stable
    m3 = load_map(save_map(m2, tmp_path / "again.yaml"))
    np.testing.assert_array_equal(m3.data, data)


def test_save_load_roundtrip_with_the_maps_own_thresholds(tmp_path):
    data = _random_trinary(5)
    m = OccupancyMap(data, 0.05, origin=(0.0, 0.0, 0.0), occupied_thresh=0.7, free_thresh=0.25)
    m2 = load_map(save_map(m, tmp_path / "out.yaml"))
    # The file carries the thresholds its grey levels round-trip with, not the source map's.
    assert (m2.occupied_thresh, m2.free_thresh) == (0.65, 0.196)
    np.testing.assert_array_equal(m2.data, data)


# -- errors -------------------------------------------------------------------------------
def test_yaml_errors(tmp_path):
    write_p5(tmp_path / "m.pgm", ALL_GREYS)
    cases = {
        "malformed": "image: m.pgm\nresolution: [0.05\norigin: [0, 0, 0]\n",
        "not a mapping": "- image\n- m.pgm\n",
        "empty": "",
        "no image": "resolution: 0.05\norigin: [0, 0, 0]\n",
        "no resolution": "image: m.pgm\norigin: [0, 0, 0]\n",
        "no origin": "image: m.pgm\nresolution: 0.05\n",
        "zero resolution": "image: m.pgm\nresolution: 0\norigin: [0, 0, 0]\n",
        "negative resolution": "image: m.pgm\nresolution: -0.05\norigin: [0, 0, 0]\n",
        "text resolution": "image: m.pgm\nresolution: fine\norigin: [0, 0, 0]\n",
        "short origin": "image: m.pgm\nresolution: 0.05\norigin: [0, 0]\n",
        "text origin": "image: m.pgm\nresolution: 0.05\norigin: [a, 0, 0]\n",
        "thresholds": "image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n"
                      "occupied_thresh: 0.1\nfree_thresh: 0.5\n",
    }
    for name, text in cases.items():
        (tmp_path / "bad.yaml").write_text(text)
        with pytest.raises(MapError):
            load_map(tmp_path / "bad.yaml")
            pytest.fail(name)
    with pytest.raises(MapError, match="resolution"):
        (tmp_path / "r.yaml").write_text(cases["zero resolution"])
        load_map(tmp_path / "r.yaml")
    with pytest.raises(MapError, match="origin"):
        (tmp_path / "o.yaml").write_text(cases["no origin"])
        load_map(tmp_path / "o.yaml")
    with pytest.raises(MapError, match="cannot read"):
        load_map(tmp_path / "missing.yaml")


def test_image_errors(tmp_path):
    img = np.full((10, 12), 254, dtype=np.uint8)
    write_p5(tmp_path / "ok.pgm", img)
    raw = (tmp_path / "ok.pgm").read_bytes()
    (tmp_path / "trunc.pgm").write_bytes(raw[:-7])
    (tmp_path / "head.pgm").write_bytes(b"P5\n12 ")
    (tmp_path / "magic.pgm").write_bytes(b"P6\n2 2\n255\n" + bytes(12))
    (tmp_path / "size.pgm").write_bytes(b"P5\n0 2\n255\n")
    (tmp_path / "hdr.pgm").write_bytes(b"P5\nab 2\n255\n" + bytes(4))
    (tmp_path / "p2.pgm").write_text("P2\n3 2\n255\n1 2 3 4\n")
    (tmp_path / "p2text.pgm").write_text("P2\n2 1\n255\n1 x\n")
    (tmp_path / "junk.png").write_bytes(b"this is not a png")
    for name, match in [("trunc.pgm", "truncated"), ("head.pgm", "truncated"),
                        ("magic.pgm", "not a PGM"), ("size.pgm", "size"),
                        ("hdr.pgm", "header"), ("p2.pgm", "truncated"),
                        ("p2text.pgm", "non-numeric"), ("junk.png", "cannot read"),
                        ("absent.pgm", "does not exist"), ("absent.png", "does not exist")]:
        with pytest.raises(MapError, match=match):
            load_map(write_yaml(tmp_path / "m.yaml", name))
    assert load_map(write_yaml(tmp_path / "m.yaml", "ok.pgm")).free.all()
