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


def read_map_meta(path: str | Path) -> MapMeta:
    path = Path(path)
    doc = _parse_yaml(path)
    for key in ("image", "resolution", "origin"):
        if key not in doc:
            raise MapError(f"map YAML {path} lacks the required key '{key}'")
    try:
        resolution = float(doc["resolution"])
        origin = [float(v) for v in doc["origin"]]
        negate = bool(int(doc.get("negate", 0)))
        occ = float(doc.get("occupied_thresh", 0.65))
        free = float(doc.get("free_thresh", 0.196))
    except (TypeError, ValueError) as e:
        raise MapError(f"map YAML {path} has a malformed value: {e}") from None
    if len(origin) != 3:
        raise MapError(f"map YAML {path}: origin must be [x, y, yaw], got {doc['origin']}")
    if not resolution > 0:
        raise MapError(f"map YAML {path}: resolution must be positive, got {resolution}")
    if not (0.0 <= free <= occ <= 1.0):
        raise MapError(
            f"map YAML {path}: need 0 <= free_thresh <= occupied_thresh <= 1, "
            f"got {free} and {occ}"
        )
    mode = str(doc.get("mode", "trinary")).lower()
    if mode not in MODES:
        raise MapError(f"map YAML {path}: unknown mode '{mode}' (choices: {', '.join(MODES)})")
    return MapMeta(resolution, tuple(origin), negate, occ, free, mode, str(doc["image"]))


def _read_image(path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    """Return (grey float array 0..255 with row 0 at the top, alpha or None)."""
    if not path.exists():
        raise MapError(f"map image {path} does not exist")
    if path.suffix.lower() in (".pgm", ".pnm"):
        return _read_pgm(path), None
    try:
        from PIL import Image

        with Image.open(path) as im:
            im.load()
            arr = np.asarray(im)
            bands = im.getbands()
    except Exception as e:  # Pillow raises many types for broken files
        raise MapError(f"cannot read map image {path}: {e}") from None
    alpha = None
    if arr.ndim == 3:
        if "A" in bands:
            alpha = arr[..., bands.index("A")]
            colour = [i for i, b in enumerate(bands) if b != "A"]
            arr = arr[..., colour]
        arr = arr.astype(np.float64).mean(axis=2)
    if arr.dtype == np.uint16 or arr.max(initial=0) > 255:
        arr = arr.astype(np.float64) * (255.0 / 65535.0)
    return arr.astype(np.float64), alpha


def _read_pgm(path: Path) -> np.ndarray:
    """Binary (P5) and ASCII (P2) PGM, 8 or 16 bit."""
    raw = path.read_bytes()
    tokens: list[bytes] = []
    pos = 0
    n = len(raw)
    while len(tokens) < 4:
        while pos < n and raw[pos:pos + 1].isspace():
            pos += 1
        if pos < n and raw[pos:pos + 1] == b"#":
            while pos < n and raw[pos:pos + 1] not in (b"\n", b"\r"):
                pos += 1
            continue
        start = pos
        while pos < n and not raw[pos:pos + 1].isspace() and raw[pos:pos + 1] != b"#":
            pos += 1
        if start == pos:
            raise MapError(f"map image {path} is not a valid PGM file (truncated header)")
        tokens.append(raw[start:pos])
    magic = tokens[0]
    if magic not in (b"P5", b"P2"):
        raise MapError(f"map image {path} is not a PGM file (magic {magic!r})")
    try:
        width, height, maxval = (int(t) for t in tokens[1:4])
    except ValueError:
        raise MapError(f"map image {path} has a malformed PGM header") from None
    if width <= 0 or height <= 0 or not 0 < maxval < 65536:
        raise MapError(f"map image {path}: bad PGM size {width}x{height} or maxval {maxval}")
    if magic == b"P5":
        pos += 1  # exactly one whitespace byte after maxval
        dtype = np.dtype(">u2") if maxval > 255 else np.dtype(np.uint8)
        need = width * height * dtype.itemsize
        if len(raw) - pos < need:
            raise MapError(
                f"map image {path} is truncated: {len(raw) - pos} of {need} pixel bytes"
            )
        arr = np.frombuffer(raw, dtype=dtype, count=width * height, offset=pos)
    else:
        try:
            arr = np.array(raw[pos:].split(), dtype=np.int64)
        except ValueError:
            raise MapError(f"map image {path} has non-numeric ASCII PGM data") from None
        if arr.size < width * height:
            raise MapError(f"map image {path} is truncated: {arr.size} of {width * height} pixels")
        arr = arr[: width * height]
    arr = arr.reshape(height, width)
    if maxval == 255 and arr.dtype == np.uint8:
        return arr  # the common case: thresholded through a 256-entry table
    return arr.astype(np.float64) * (255.0 / maxval)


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
    grey, alpha = _read_image(image_path)
    data = grid_from_image(grey, meta, alpha)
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
