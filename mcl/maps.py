"""Occupancy grid maps in the ROS map_server format (YAML + PGM/PNG/...).

Semantics follow nav2_map_server (``map_io.cpp``):

* the image's row 0 is the *top* of the map; grid row 0 here is the *bottom* (we flip), so
  ``grid[iy, ix]`` is the cell whose lower-left corner is ``origin + (ix, iy) * resolution``
  (before the origin yaw);
* ``origin: [x, y, yaw]`` is the pose of the lower-left corner of the lower-left cell;
* occupancy probability ``p = (255 - v) / 255`` for a grey value v (``p = v / 255`` if
  ``negate``); colour images are averaged over their channels; an alpha channel of 0 makes a
  pixel unknown in trinary and scale modes;
* mode ``trinary`` (default): occupied if p > occupied_thresh, free if p < free_thresh, else
  unknown; ``scale``: free/occupied as trinary, in between p scaled to 0..100; ``raw``: the
  value itself (0..100 occupancy, 255 or >100 unknown).

Cell states are stored as int8: -1 unknown, 0 free, 100 occupied (nav_msgs/OccupancyGrid), with
values in between in scale/raw mode. Like nav2_amcl's map conversion, the localizer treats only 0
as free and only 100 as occupied; anything else is unknown.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import MapError, PoseError

UNKNOWN = -1
FREE = 0
OCCUPIED = 100
MODES = ("trinary", "scale", "raw")


@dataclass(frozen=True)
class MapMeta:
    """The map_server YAML fields that define geometry and thresholds."""

    resolution: float
    origin: tuple[float, float, float]
    negate: bool = False
    occupied_thresh: float = 0.65
    free_thresh: float = 0.196
    mode: str = "trinary"
    image: str = ""


class OccupancyMap:
    """A 2-D occupancy grid with map_server geometry.

    ``data``: int8 array (height, width), row 0 at the bottom (lowest y), values -1 unknown,
    0..100 occupancy. The map frame maps to the grid frame by the origin pose.
    """

    def __init__(self, data: np.ndarray, resolution: float, origin=(0.0, 0.0, 0.0),
                 occupied_thresh: float = 0.65, free_thresh: float = 0.196,
                 source: str = "") -> None:
        data = np.asarray(data)
        if data.ndim != 2 or data.size == 0:
            raise MapError(f"map data must be a non-empty 2-D array, got shape {data.shape}")
        if not (math.isfinite(resolution) and resolution > 0):
            raise MapError(f"map resolution must be positive, got {resolution}")
        origin = tuple(float(v) for v in origin)
        if len(origin) != 3 or not all(math.isfinite(v) for v in origin):
            raise MapError(f"map origin must be three finite numbers [x, y, yaw], got {origin}")
        self.data = np.ascontiguousarray(data, dtype=np.int8)
        self.resolution = float(resolution)
        self.origin = origin
        self.occupied_thresh = float(occupied_thresh)
        self.free_thresh = float(free_thresh)
        self.source = source

    # -- geometry -------------------------------------------------------------------------
    @property
    def height(self) -> int:
        return int(self.data.shape[0])

    @property
    def width(self) -> int:
        return int(self.data.shape[1])

    @property
    def occupied(self) -> np.ndarray:
        """Boolean mask of occupied cells. As nav2_amcl's map conversion: value 100 only."""
        return self.data == OCCUPIED

    @property
    def free(self) -> np.ndarray:
        """Boolean mask of free cells. As nav2_amcl: value 0 only (scale/raw intermediates
        count as unknown)."""
        return self.data == FREE

    @property
    def unknown(self) -> np.ndarray:
        return self.data < 0

    def extent(self) -> tuple[float, float, float, float]:
        """(xmin, xmax, ymin, ymax) of the grid in the map frame, ignoring the origin yaw."""
        ox, oy, _ = self.origin
        return (ox, ox + self.width * self.resolution, oy, oy + self.height * self.resolution)

    def world_to_grid(self, xy: np.ndarray) -> np.ndarray:
        """Map-frame points (..., 2) to continuous grid coordinates (..., 2) in cells
        (cell (ix, iy) spans [ix, ix+1) x [iy, iy+1))."""
        xy = np.asarray(xy, dtype=np.float64)
        ox, oy, oyaw = self.origin
        dx, dy = xy[..., 0] - ox, xy[..., 1] - oy
        c, s = math.cos(oyaw), math.sin(oyaw)
        gx = (c * dx + s * dy) / self.resolution
        gy = (-s * dx + c * dy) / self.resolution
        return np.stack([gx, gy], axis=-1)

    def grid_to_world(self, gxy: np.ndarray) -> np.ndarray:
        """Continuous grid coordinates (cells) to map-frame points."""
        gxy = np.asarray(gxy, dtype=np.float64) * self.resolution
        ox, oy, oyaw = self.origin
        c, s = math.cos(oyaw), math.sin(oyaw)
        return np.stack([ox + c * gxy[..., 0] - s * gxy[..., 1],
                         oy + s * gxy[..., 0] + c * gxy[..., 1]], axis=-1)

    def cell_of(self, x: float, y: float) -> tuple[int, int] | None:
        """(ix, iy) of the cell holding map point (x, y), or None when off the map."""
        g = self.world_to_grid(np.array([x, y]))
        ix, iy = int(math.floor(g[0])), int(math.floor(g[1]))
        if 0 <= ix < self.width and 0 <= iy < self.height:
            return ix, iy
        return None

    def check_pose(self, x: float, y: float) -> None:
        """Raise PoseError unless (x, y) is finite, on the map and not in an occupied cell."""
        if not (math.isfinite(x) and math.isfinite(y)):
            raise PoseError(f"pose ({x}, {y}) is not finite")
        cell = self.cell_of(x, y)
        if cell is None:
            xmin, xmax, ymin, ymax = self.extent()
            raise PoseError(
                f"pose ({x:.3f}, {y:.3f}) is outside the map "
                f"(x {xmin:.2f}..{xmax:.2f}, y {ymin:.2f}..{ymax:.2f})"
            )
        if self.occupied[cell[1], cell[0]]:
            raise PoseError(f"pose ({x:.3f}, {y:.3f}) lies in an occupied map cell")

    def free_cell_centres(self) -> np.ndarray:
        """Map-frame centres (k, 2) of all free cells."""
        iy, ix = np.nonzero(self.free)
        return self.grid_to_world(np.stack([ix + 0.5, iy + 0.5], axis=-1))


# -- loading ------------------------------------------------------------------------------
def _parse_yaml(path: Path) -> dict:
    from .textfiles import load_yaml

    doc = load_yaml(path, "map YAML", MapError)
    if not isinstance(doc, dict):
        raise MapError(f"map YAML {path} must be a mapping with image/resolution/origin keys")
    return doc


# Limits on map geometry: far beyond any real map, small enough that nothing overflows.
RESOLUTION_RANGE = (1e-4, 100.0)  # m per cell
MAX_ORIGIN = 1e7  # m: |origin x|, |origin y|
# Cells of a map image: 2.5e8 is 790 m x 790 m at 5 cm (the likelihood field then needs about
# 2 GB); larger images are refused before they are decoded.
MAX_MAP_CELLS = 250_000_000


def _number(doc: dict, key: str, path: Path, default=None) -> float:
    v = doc.get(key, default)
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise MapError(f"map YAML {path}: {key} must be a number, got {v!r}")
    try:
        f = float(v)
    except OverflowError:
        raise MapError(f"map YAML {path}: {key} {v} is out of range") from None
    if not math.isfinite(f):
        raise MapError(f"map YAML {path}: {key} must be finite, got {v!r}")
    return f


def read_map_meta(path: str | Path) -> MapMeta:
    path = Path(path)
    doc = _parse_yaml(path)
    for key in ("image", "resolution", "origin"):
        if key not in doc:
            raise MapError(f"map YAML {path} lacks the required key '{key}'")
    resolution = _number(doc, "resolution", path)
    lo, hi = RESOLUTION_RANGE
    if not lo <= resolution <= hi:
        raise MapError(f"map YAML {path}: resolution must be positive, in [{lo:g}, {hi:g}] m "
                       f"per cell, got {resolution}")
    raw_origin = doc["origin"]
    if not isinstance(raw_origin, (list, tuple)) or len(raw_origin) != 3:
        raise MapError(f"map YAML {path}: origin must be [x, y, yaw], got {raw_origin!r}")
    origin = [_number({"origin": v}, "origin", path) for v in raw_origin]
    if max(abs(origin[0]), abs(origin[1])) > MAX_ORIGIN:
        raise MapError(f"map YAML {path}: origin x, y must be within +-{MAX_ORIGIN:g} m, got "
                       f"{origin[:2]}")
    negate = doc.get("negate", 0)
    if isinstance(negate, (int, float)) and negate in (0, 1):
        negate = bool(negate)
    else:
        raise MapError(f"map YAML {path}: negate must be 0 or 1 (or false/true), got {negate!r}")
    occ = _number(doc, "occupied_thresh", path, 0.65)
    free = _number(doc, "free_thresh", path, 0.196)
    if not (0.0 <= free <= occ <= 1.0):
        raise MapError(
            f"map YAML {path}: need 0 <= free_thresh <= occupied_thresh <= 1, "
            f"got {free} and {occ}"
        )
    mode = doc.get("mode", "trinary")
    if not isinstance(mode, str) or mode.lower() not in MODES:
        raise MapError(f"map YAML {path}: unknown mode {mode!r} (choices: {', '.join(MODES)})")
    image = doc["image"]
    if not isinstance(image, str) or not image.strip():
        raise MapError(f"map YAML {path}: image must be a file name, got {image!r}")
    return MapMeta(resolution, tuple(origin), negate, occ, free, mode.lower(), image)


def _check_cells(path: Path, width: int, height: int, bytes_per_cell: int = 1) -> None:
    """Refuse images too large to be a map, or to fit in memory, before decoding them."""
    cells = width * height
    if cells > MAX_MAP_CELLS:
        raise MapError(f"map image {path} is {width} x {height} = {cells:.3g} cells, more than "
                       f"the {MAX_MAP_CELLS:.3g} a map may have (a decompression bomb or a "
                       f"wrong file?)")
    from .memory import check_fits

    check_fits(cells * (bytes_per_cell + 1), f"decoding map image {path} "
               f"({width} x {height})", MapError)


class _Levels:
    """An image as integer grey levels 0..maxval (row 0 at the top), optional alpha (uint8),
    optional per-level grey override (a palette, or a channel sum)."""

    def __init__(self, levels: np.ndarray, maxval: int, alpha: np.ndarray | None = None,
                 grey_of_level: np.ndarray | None = None, alpha_of_level=None) -> None:
        self.levels = levels
        self.maxval = maxval
        self.alpha = alpha
        self.grey_of_level = grey_of_level  # float64 0..255 per level (else level*255/maxval)
        self.alpha_of_level = alpha_of_level  # uint8 per level (palette transparency)


def _read_image(path: Path) -> _Levels:
    if not path.exists():
        raise MapError(f"map image {path} does not exist")
    if path.is_dir():
        raise MapError(f"map image {path} is a directory, not an image file")
    if not path.is_file():
        raise MapError(f"map image {path} is not a regular file")
    if path.suffix.lower() in (".pgm", ".pnm"):
        levels, maxval = _read_pgm_levels(path)
        return _Levels(levels, maxval)
    return _read_pil(path)


def _read_pil(path: Path) -> _Levels:
    """PNG and the other Pillow formats, kept as integer levels (no float image)."""
    try:
        from PIL import Image
    except ImportError:  # pragma: no cover - pillow is a dependency
        raise MapError(f"cannot read map image {path}: Pillow is not installed") from None
    import warnings

    try:
        with warnings.catch_warnings():  # the size is checked below (library never prints)
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            im = Image.open(path)
    except Image.DecompressionBombError as e:
        raise MapError(f"map image {path} is too large to be a map: {e}") from None
    except Exception as e:  # Pillow raises many types for broken files
        raise MapError(f"cannot read map image {path}: {e}") from None
    with im:
        width, height = im.size
        if width <= 0 or height <= 0:
            raise MapError(f"map image {path} has no pixels ({width} x {height})")
        bands = len(im.getbands())
        _check_cells(path, width, height, max(bands, 2))
        try:
            mode = im.mode
            if mode == "1":
                im = im.convert("L")
                mode = "L"
            elif mode == "P":
                return _palette(im, path)
            elif mode in ("PA", "La", "RGBa", "CMYK", "YCbCr", "LAB", "HSV", "RGBX"):
                im = im.convert("RGBA" if "A" in mode or "a" in mode else "RGB")
                mode = im.mode
            elif mode == "F":
                raise MapError(f"map image {path} is a floating-point image; map_server maps "
                               f"are 8- or 16-bit grey or colour images")
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", Image.DecompressionBombWarning)
                im.load()
            arr = np.asarray(im)
        except MapError:
            raise
        except Exception as e:
            raise MapError(f"cannot read map image {path}: {e}") from None
    if mode in ("L", "I;16", "I;16B", "I;16L", "I;16N", "I"):
        if arr.dtype == np.uint8:
            return _Levels(arr, 255)
        if arr.size and (int(arr.min()) < 0 or int(arr.max()) > 65535):
            raise MapError(f"map image {path}: pixel values {int(arr.min())}..{int(arr.max())} "
                           f"are outside 0..65535")
        return _Levels(arr.astype(np.uint16, copy=False), 65535)
    if mode == "LA":
        return _Levels(np.ascontiguousarray(arr[..., 0]), 255, np.ascontiguousarray(arr[..., 1]))
    if mode in ("RGB", "RGBA"):
        if arr.dtype != np.uint8:
            raise MapError(f"map image {path}: unsupported {arr.dtype} colour image")
        total = np.zeros(arr.shape[:2], dtype=np.uint16)
        for c in range(3):
            total += arr[..., c]
        alpha = np.ascontiguousarray(arr[..., 3]) if mode == "RGBA" else None
        del arr
        return _Levels(total, 765, alpha, np.arange(766, dtype=np.float64) / 3.0)
    raise MapError(f"map image {path}: unsupported image mode {mode}")


def _palette(im, path: Path) -> _Levels:
    """A palette image: the index image plus the grey (and alpha) of each palette entry."""
    try:
        im.load()
        idx = np.asarray(im)
        pal = im.getpalette("RGBA") if "transparency" in im.info else im.getpalette("RGB")
    except Exception as e:
        raise MapError(f"cannot read map image {path}: {e}") from None
    ch = 4 if "transparency" in im.info else 3
    pal = np.asarray(pal or [], dtype=np.float64).reshape(-1, ch)
    entries = np.zeros((256, ch), dtype=np.float64)
    entries[:min(len(pal), 256)] = pal[:256]
    grey = entries[:, :3].mean(axis=1)
    alpha = entries[:, 3].astype(np.uint8) if ch == 4 else None
    return _Levels(idx.astype(np.uint8, copy=False), 255, None, grey, alpha)


def _read_pgm_levels(path: Path) -> tuple[np.ndarray, int]:
    """Binary (P5) and ASCII (P2) PGM, 8 or 16 bit: (levels uint8/uint16, row 0 at the top,
    maxval). Every header and data oddity is a MapError naming the file."""
    try:
        size = path.stat().st_size
        with open(path, "rb") as fh:
            head = fh.read(1 << 16)  # header and comments (a long comment is legal)
    except OSError as e:
        raise MapError(f"cannot read map image {path}: {e.strerror or e}") from None
    tokens: list[bytes] = []
    pos = 0
    n = len(head)
    while len(tokens) < 4:
        while pos < n and head[pos:pos + 1].isspace():
            pos += 1
        if pos < n and head[pos:pos + 1] == b"#":
            while pos < n and head[pos:pos + 1] not in (b"\n", b"\r"):
                pos += 1
            continue
        start = pos
        while pos < n and not head[pos:pos + 1].isspace() and head[pos:pos + 1] != b"#":
            pos += 1
        if start == pos or pos >= n:
            raise MapError(f"map image {path} is not a valid PGM file (truncated or overlong "
                           f"header)")
        tokens.append(head[start:pos])
    magic = tokens[0]
    if magic not in (b"P5", b"P2"):
        raise MapError(f"map image {path} is not a PGM file (magic {magic[:8]!r}; P5 or P2 "
                       f"expected)")
    if not all(t.isdigit() and len(t) <= 20 for t in tokens[1:4]):
        raise MapError(f"map image {path} has a malformed PGM header (width height maxval "
                       f"must be positive integers, got {b' '.join(tokens[1:4])[:60]!r})")
    width, height, maxval = (int(t) for t in tokens[1:4])
    if width <= 0 or height <= 0:
        raise MapError(f"map image {path}: bad PGM size {width} x {height}")
    if not 0 < maxval < 65536:
        raise MapError(f"map image {path}: PGM maxval must be 1..65535, got {maxval}")
    dtype = np.dtype(">u2") if maxval > 255 else np.dtype(np.uint8)
    cells = width * height
    if magic == b"P5":
        pos += 1  # exactly one whitespace byte after maxval
        need = cells * dtype.itemsize
        if size - pos < need:  # before reading (or allocating) anything
            raise MapError(f"map image {path} is truncated: {max(size - pos, 0)} of the "
                           f"{need} pixel bytes its header ({width} x {height}, maxval "
                           f"{maxval}) declares")
        _check_cells(path, width, height, dtype.itemsize)
        try:
            arr = np.fromfile(path, dtype=dtype, count=cells, offset=pos)
        except (OSError, ValueError) as e:
            raise MapError(f"cannot read map image {path}: {e}") from None
        if arr.size < cells:
            raise MapError(f"map image {path} is truncated: {arr.size} of {cells} pixels")
        if dtype.itemsize == 2:
            arr = arr.astype(np.uint16)
        top = int(arr.max())
        if top > maxval:
            k = int(np.argmax(arr > maxval))
            raise MapError(f"map image {path}: pixel (row {k // width}, column {k % width}) is "
                           f"{top if arr[k] == top else int(arr[k])}, above the PGM maxval "
                           f"{maxval}")
    else:
        if size - pos < 2 * cells - 1:  # each value needs a digit and a separator
            raise MapError(f"map image {path} is truncated: {max(size - pos, 0)} bytes cannot "
                           f"hold the {cells} ASCII pixels its header declares")
        _check_cells(path, width, height, 8)
        try:
            raw = path.read_bytes()[pos:]
        except OSError as e:
            raise MapError(f"cannot read map image {path}: {e.strerror or e}") from None
        vals = raw.split()
        if len(vals) < cells:
            raise MapError(f"map image {path} is truncated: {len(vals)} of {cells} pixels")
        vals = vals[:cells]
        if not b"".join(vals).isdigit():
            bad = next(v for v in vals if not v.isdigit())
            raise MapError(f"map image {path}: ASCII PGM pixel {bad[:20].decode('latin-1')!r} "
                           f"is non-numeric or negative (0..maxval expected)")
        longest = max(len(v) for v in vals)
        if longest > 5 and max(int(v) for v in vals if len(v) > 5) > maxval:
            bad = next(v for v in vals if len(v) > 5 and int(v) > maxval)
            raise MapError(f"map image {path}: pixel value {bad[:24].decode()} is above the "
                           f"PGM maxval {maxval}")
        arr = np.array([int(v) for v in vals] if longest > 5 else vals, dtype=np.int64)
        top = int(arr.max())
        if top > maxval:
            k = int(np.argmax(arr > maxval))
            raise MapError(f"map image {path}: pixel (row {k // width}, column {k % width}) is "
                           f"{int(arr[k])}, above the PGM maxval {maxval}")
        arr = arr.astype(np.uint16 if maxval > 255 else np.uint8)
    return arr.reshape(height, width), maxval


def _read_pgm(path: Path) -> np.ndarray:
    """Grey image of a PGM (row 0 at the top): uint8 levels when maxval is 255, else float64
    0..255 (kept for callers of the old interface; the loader uses the levels directly)."""
    levels, maxval = _read_pgm_levels(path)
    if maxval == 255 and levels.dtype == np.uint8:
        return levels
    return levels.astype(np.float64) * (255.0 / maxval)


def _grid_from_levels(img: _Levels, meta: MapMeta) -> np.ndarray:
    """map_server thresholds through a table over the levels: memory is the int8 grid plus
    the integer image, never a float image."""
    if img.grey_of_level is not None:
        grey = img.grey_of_level
    else:
        grey = np.arange(img.maxval + 1, dtype=np.float64) * (255.0 / img.maxval)
    lut = grid_from_image(grey[None, :], meta)[0]
    out = lut[img.levels[::-1]]
    if meta.mode != "raw":
        alpha = img.alpha
        if alpha is None and img.alpha_of_level is not None:
            alpha = img.alpha_of_level[img.levels]
        if alpha is not None:
            out[np.asarray(alpha)[::-1] == 0] = UNKNOWN
    return np.ascontiguousarray(out)


def grid_from_image(grey: np.ndarray, meta: MapMeta, alpha: np.ndarray | None = None
                    ) -> np.ndarray:
    """Apply map_server's thresholds to an image (row 0 at the top); returns the int8 grid
    with row 0 at the bottom."""
    if isinstance(grey, np.ndarray) and grey.dtype == np.uint8 and alpha is None:
        # Every grey level maps to one cell state: classify the 256 levels once, then gather.
        lut = grid_from_image(np.arange(256, dtype=np.float64)[None, :], meta)[0]
        return np.ascontiguousarray(lut[grey[::-1]])
    grey = np.asarray(grey, dtype=np.float64)
    if meta.mode == "raw":
        v = np.rint(grey)
        out = np.where(v > 100, UNKNOWN, v).astype(np.int8)
    else:
        p = grey / 255.0 if meta.negate else (255.0 - grey) / 255.0
        out = np.full(grey.shape, UNKNOWN, dtype=np.int8)
        out[p > meta.occupied_thresh] = OCCUPIED
        out[p < meta.free_thresh] = FREE
        if meta.mode == "scale":
            mid = (p >= meta.free_thresh) & (p <= meta.occupied_thresh)
            span = max(meta.occupied_thresh - meta.free_thresh, 1e-12)
            scaled = np.rint(100.0 * (p - meta.free_thresh) / span)  # as nav2 map_io
            out[mid] = scaled[mid].astype(np.int8)
        if alpha is not None:
            out[np.asarray(alpha) == 0] = UNKNOWN
    return np.ascontiguousarray(out[::-1])


def load_map(path: str | Path) -> OccupancyMap:
    """Load a map_server YAML and its image. Raises MapError on any problem."""
    path = Path(path)
    meta = read_map_meta(path)
    image_path = Path(meta.image)
    if not image_path.is_absolute():
        image_path = path.parent / image_path
    data = _grid_from_levels(_read_image(image_path), meta)
    return OccupancyMap(data, meta.resolution, meta.origin, meta.occupied_thresh,
                        meta.free_thresh, source=str(path))


def save_map(omap: OccupancyMap, path: str | Path) -> Path:
    """Write ``omap`` as map_server YAML + PGM (trinary: 0 occupied, 254 free, 205 unknown).

    The thresholds written are the ones this encoding round-trips with (0.65 / 0.196: grey
    205 is p = 0.19608, just above free_thresh), whatever the map was loaded with."""
    path = Path(path)
    pgm = path.with_suffix(".pgm")
    img = np.full(omap.data.shape, 205, dtype=np.uint8)
    img[omap.free] = 254
    img[omap.occupied] = 0
    img = img[::-1]
    header = f"P5\n# CREATOR: mcl {omap.resolution:.3f} m/pix\n{omap.width} {omap.height}\n255\n"
    pgm.write_bytes(header.encode() + img.tobytes())
    ox, oy, oyaw = omap.origin
    path.write_text(
        f"image: {pgm.name}\nresolution: {omap.resolution:.6f}\n"
        f"origin: [{ox:.6f}, {oy:.6f}, {oyaw:.6f}]\nnegate: 0\n"
        "occupied_thresh: 0.65\nfree_thresh: 0.196\n"
        f"mode: trinary\n"
    )
    return path
