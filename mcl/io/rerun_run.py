"""``run.rrd``: the run for the rerun viewer (``mcl localize --viz rerun``), the same frames
as run.mcap (:class:`~mcl.runview.RunFrame`), streamed to the file as the run goes.

Needs the ``rerun-sdk`` package (the ``rerun`` extra: ``pip install 'mcl-mirror[rerun]'``);
:func:`require_rerun` raises a one-line :class:`~mcl.errors.ConfigError` when it is absent.

Entities (the 3-D space ``world`` is the map frame, z = 0; timelines ``stamp``, the scan's
stamp, and ``scan``, its index):

* ``world/map`` (static): the map as a GridMap (free white, occupied black, unknown grey);
* ``world/ground_truth`` (static, with ``--gt``): the reference path;
* ``world/robot`` (per scan): the base pose, ``world/robot/laser`` the mount,
  ``world/robot/laser/scan`` the scan's returns, ``world/robot/folded_before`` /
  ``folded_after`` (updates) the beams the mirror stage folded, as measured and where it put
  them;
* ``world/pose_2sigma`` (per scan): the 2-sigma ellipse of the position covariance;
* ``world/particles`` (updates): the particle subsample as arrows;
* ``world/mirrors`` and ``world/mirrors/band_2sigma`` (updates): the tracked mirrors and the
  2-sigma band of their lines;
* ``health/fit``, ``health/ess``, ``health/cluster_weight`` (scalars per scan) and
  ``health/status`` (a text log line when the status changes, level INFO / WARN / ERROR).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from ..maps import OccupancyMap
from ..runview import RunFrame, mirror_band

__all__ = ["RerunRunWriter", "require_rerun"]


def require_rerun():
    """The ``rerun`` module, or a ConfigError saying how to get it."""
    try:
        import rerun as rr
    except ImportError:
        raise ConfigError("--viz rerun needs the rerun-sdk package: pip install "
                          "'mcl-mirror[rerun]' (or pip install rerun-sdk)") from None
    return rr


def _quat(yaw: float, upside_down: bool = False) -> list[float]:
    c, s = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return [c, s, 0.0, 0.0] if upside_down else [0.0, 0.0, s, c]  # (x, y, z, w)


def _xyz(p2: np.ndarray) -> np.ndarray:
    p2 = np.asarray(p2, dtype=np.float64).reshape(-1, 2)
    return np.column_stack([p2, np.zeros(p2.shape[0])])


def _ellipse(cov2: np.ndarray, center, sigmas: float = 2.0, n: int = 33) -> np.ndarray:
    w, v = np.linalg.eigh(0.5 * (cov2 + cov2.T))
    t = np.linspace(0.0, 2.0 * math.pi, n)
    circle = np.column_stack([np.cos(t), np.sin(t)]) * (sigmas * np.sqrt(np.maximum(w, 0.0)))
    return _xyz(circle @ v.T + np.asarray(center, dtype=np.float64))


class RerunRunWriter:
    """Streams :class:`~mcl.runview.RunFrame` s into a rerun recording file (module
    docstring). ``reference``: (stamps (n,), poses (n, 3)) of the base, drawn as a path."""

    def __init__(self, path: str | Path, title: str = "mcl", reference=None) -> None:
        rr = require_rerun()
        self.rr = rr
        self.path = Path(path)
        self.rec = rr.RecordingStream("mcl", make_default=False)
        self.rec.save(str(self.path))
        self.rec.send_recording_name(title or "mcl run")
        self.n = 0
        self._status = None
        self._mount = None
        self._map = False
        self._folded_shown = False
        self.closed = False
        if reference is not None:
            _, ps = reference
            ps = np.asarray(ps, dtype=np.float64).reshape(-1, 3)
            if ps.shape[0] > 1:
                self.rec.log("world/ground_truth", rr.LineStrips3D(
                    [_xyz(ps[:, :2])], colors=[(60, 160, 60)], radii=0.02), static=True)

    def write_map(self, omap: OccupancyMap, stamp: float) -> None:
        if self._map or omap is None:
            return
        rr = self.rr
        d = omap.data
        img = np.full(d.shape, 160, dtype=np.uint8)  # unknown
        img[d == 0] = 255
        img[d >= 65] = 0
        img[(d > 0) & (d < 65)] = 200
        x, y, yaw = omap.origin
        self.rec.log("world/map", rr.GridMap(
            data=np.ascontiguousarray(img).tobytes(),
            format=rr.components.ImageFormat(width=omap.width, height=omap.height,
                                             color_model="L", channel_datatype="U8"),
            cell_size=omap.resolution, translation=[x, y, -0.01],
            rotation_axis_angle=rr.RotationAxisAngle(axis=[0, 0, 1], radians=yaw)),
            static=True)
        self._map = True

    def add(self, fr: RunFrame) -> None:
        rr, rec = self.rr, self.rec
        rec.set_time("stamp", timestamp=float(fr.stamp))
        rec.set_time("scan", sequence=self.n)
        self.n += 1
        est = fr.est
        p = est.pose
        rec.log("world/robot", rr.Transform3D(translation=[p.x, p.y, 0.0],
                                              quaternion=rr.Quaternion(xyzw=_quat(p.yaw))))
        if fr.mount != self._mount:
            m = fr.mount
            rec.log("world/robot/laser", rr.Transform3D(
                translation=[m.x, m.y, 0.0],
                quaternion=rr.Quaternion(xyzw=_quat(m.yaw, m.upside_down))))
            self._mount = m
        s = fr.scan
        if s is not None:
            r = s.ranges.astype(np.float64)
            b = s.bearings()
            ok = np.isfinite(r) & (r >= s.range_min) & (r <= s.range_max)
            rec.log("world/robot/laser/scan", rr.Points3D(
                _xyz(np.column_stack([r[ok] * np.cos(b[ok]), r[ok] * np.sin(b[ok])])),
                colors=[(40, 110, 255)], radii=0.03))
        rec.log("world/pose_2sigma", rr.LineStrips3D(
            [_ellipse(np.asarray(est.covariance)[:2, :2], (p.x, p.y))],
            colors=[(255, 0, 255)], radii=0.01))
        h = est.health
        if h is not None:
            for key, v in (("fit", h.fit), ("ess", h.ess), ("cluster_weight", h.cluster_weight)):
                if math.isfinite(v):
                    rec.log(f"health/{key}", rr.Scalars(float(v)))
            if h.status != self._status:
                level = {"ok": "INFO", "uncertain": "WARN", "lost": "ERROR"}.get(h.status, "WARN")
                rec.log("health/status", rr.TextLog(
                    h.status + (f": {h.reason}" if h.reason else ""), level=level))
                self._status = h.status
        if fr.particles is not None:
            q = np.asarray(fr.particles, dtype=np.float64).reshape(-1, 3)
            rec.log("world/particles", rr.Arrows3D(
                origins=_xyz(q[:, :2]),
                vectors=_xyz(0.15 * np.column_stack([np.cos(q[:, 2]), np.sin(q[:, 2])])),
                colors=[(255, 140, 0)], radii=0.005))
        fb = fr.folded
        if fb is not None:
            some = fb.before.shape[0] > 0 or fb.after.shape[0] > 0
            if some or self._folded_shown:
                rec.log("world/robot/folded_before", rr.Points3D(
                    _xyz(fb.before), colors=[(230, 40, 40)], radii=0.04))
                rec.log("world/robot/folded_after", rr.Points3D(
                    _xyz(fb.after), colors=[(40, 220, 40)], radii=0.04))
            self._folded_shown = some
        if fr.mirrors is not None:
            segs, bands, cols, labels = [], [], [], []
            for mv in fr.mirrors:
                segs.append(_xyz(np.array([mv.p1, mv.p2])))
                left, right = mirror_band(mv, 2.0)
                bands.append(_xyz(np.vstack([left, right[::-1], left[:1]])))
                cols.append((25, 200, 255) if mv.confirmed else (255, 150, 25))
                labels.append(f"mirror {mv.id}{'' if mv.confirmed else ' (tentative)'}")
            rec.log("world/mirrors", rr.LineStrips3D(segs, colors=cols, labels=labels,
                                                     radii=0.03))
            rec.log("world/mirrors/band_2sigma", rr.LineStrips3D(bands, colors=cols,
                                                                 radii=0.01))

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        self.rec.flush()
        self.rec.disconnect()
