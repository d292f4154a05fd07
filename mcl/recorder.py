"""What a localization run leaves in its folder, written while it runs and completed however it
stops: ``RunRecorder`` (used by ``mcl localize``; meant for any live source of estimates, e.g.
a ROS 2 node recording a session).

API (stable)::

    rec = RunRecorder(out_dir, omap, reference=None, stage=None, title="run")
    for ...:
        est = loc.update(odom, scan)
        rec.add(scan.stamp, est, n_beams=scan.n_beams)   # one call per processed scan
    summary = rec.close(error=None, interrupted=False, extra={...})

or as a context manager (``with RunRecorder(...) as rec:``), which closes with
``interrupted=True`` (and the exception as ``error``) when the block raises.

Streamed while running (line-buffered, flushed at least every ``flush_s`` seconds, so a run
killed hard keeps what it wrote): ``trajectory.tum`` (one TUM line per processed scan, the base
pose in the map frame) and ``health.csv`` (header row, then one row per processed scan:
``stamp,status,fit,ess,cluster_weight,cov_xx,cov_yy,cov_aa,updated,beams_valid,reason``).

Written by ``close``: ``summary.json`` (counts, update timing, final estimate, health summary
``{lost_share, uncertain_share, lost_episodes: [[t_start, t_end], ...], ...}``, ATE when a
reference was given, ``interrupted``, ``error``, merged with ``extra``), ``mirrors.json``
(when ``stage`` reports mirrors) and ``trajectory.png`` (the path coloured by health status,
over the map, with the reference). ``close`` is idempotent and returns the summary dict;
it never raises for a failing plot or evaluation (the reason goes into the summary).

With ``mcap=True`` the recorder also streams ``run.mcap`` (:mod:`mcl.io.rosbag.runfile`: the
scan, the estimate, the health, TF map -> odom -> base_link -> laser, the map once, and on
filter updates a particle subsample, the tracked mirrors and the folded beams; the reference
on /ground_truth), for Foxglove, RViz (``ros2 bag play``) and evo. It needs from ``add`` the
``scan``, ``odom`` (the base in the odometry frame), ``mount`` and ``particles`` (an object
with ``poses`` and ``weights``, e.g. the localizer's particle set). The file is finished by
``close`` (summary and footer written however the run stops); a failure to write it is
reported in ``summary["run_file"]["error"]`` and stops only the run file. ``viz="rerun"``
streams the same frames to ``run.rrd`` for the rerun viewer (:mod:`mcl.io.rerun_run`; needs
rerun-sdk), reported in ``summary["rerun_file"]``.

``add`` arguments: ``scan_stamp`` (s), ``est`` an :class:`mcl.types.Estimate`; ``n_beams``
the scan's beam count (for the mirror-beam share). An estimate whose ``health.skipped`` is set
(a frame the localizer refused, e.g. absurd odometry) is not written as a pose: it is counted
in ``counts.skipped_frames`` and its note (with a count) added to ``counts.notes``; one whose
``health.restored`` is set is counted in ``counts.restored_non_finite``.
"""

from __future__ import annotations

import csv
import json
import math
import time
from pathlib import Path

import numpy as np

from .errors import MclError, TrajectoryError
from .jsonutil import jsonable
from .maps import OccupancyMap
from .types import Estimate

__all__ = ["RunRecorder", "HEALTH_COLUMNS", "health_summary", "read_health_csv"]

HEALTH_COLUMNS = ("stamp", "status", "fit", "ess", "cluster_weight", "cov_xx", "cov_yy",
                  "cov_aa", "updated", "beams_valid", "reason")
MAX_NOTES = 20  # distinct notes kept in the summary (each with its count)


def _percentile(values: list[float], q: float) -> float | None:
    return float(np.percentile(values, q)) if values else None


def _num(v) -> str:
    v = float(v)
    return f"{v:.6g}" if math.isfinite(v) else "nan"


def _stamp(v) -> str:
    v = float(v)
    return f"{v:.6f}" if math.isfinite(v) else "nan"


def health_summary(stamps, statuses) -> dict:
    """``{lost_share, uncertain_share, ok_share, lost_episodes, lost_s}`` of a run's per-scan
    statuses: shares of the processed scans; an episode is a maximal run of consecutive
    ``lost`` scans, given as [stamp of its first, stamp of its last lost scan]; ``lost_s``
    the summed episode durations."""
    st = np.asarray(stamps, dtype=np.float64)
    status = np.asarray(statuses, dtype=object)
    n = int(status.size)
    lost = status == "lost"
    episodes: list[list[float]] = []
    i = 0
    while i < n:
        if lost[i]:
            j = i
            while j + 1 < n and lost[j + 1]:
                j += 1
            episodes.append([float(st[i]), float(st[j])])
            i = j + 1
        else:
            i += 1
    share = (lambda m: float(np.count_nonzero(m)) / n) if n else (lambda m: 0.0)
    return {"lost_share": share(lost), "uncertain_share": share(status == "uncertain"),
            "ok_share": share(status == "ok"), "lost_episodes": episodes,
            "lost_s": float(sum(b - a for a, b in episodes)), "scans": n}


def read_health_csv(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(stamps, statuses) of a health.csv written by RunRecorder."""
    path = Path(path)
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            rows = list(csv.DictReader(fh))
    except OSError as e:
        raise TrajectoryError(f"cannot read {path}: {e.strerror or e}") from None
    except UnicodeDecodeError as e:
        raise TrajectoryError(f"{path} is not a text file: {e.reason}") from None
    try:
        stamps = np.array([float(r["stamp"]) for r in rows], dtype=np.float64)
        status = np.array([r["status"] for r in rows], dtype=object)
    except (KeyError, TypeError, ValueError):
        raise TrajectoryError(f"{path} is not a health.csv (needs columns stamp, status)"
                              ) from None
    return stamps, status


class RunRecorder:
    """Streams a run's trajectory and health into ``out_dir``; writes the summary on close.

    ``omap``: the map (for the plot; None: no plot); ``reference``: a Trajectory of base poses
    for the ATE (None: none); ``stage``: the preprocessing stage (its ``summary()`` goes into
    summary.json, its mirrors into mirrors.json); ``title``: the plot's title prefix;
    ``plot``: write trajectory.png on close. See the module docstring for the files.
    """

    def __init__(self, out_dir: str | Path, omap: OccupancyMap | None = None, reference=None,
                 stage=None, title: str = "", plot: bool = True, flush_s: float = 1.0,
                 mcap: bool = False, frames: dict | None = None, viz: str | None = None
                 ) -> None:
        self.out = Path(out_dir)
        try:
            self.out.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise TrajectoryError(f"cannot create output folder {self.out}: "
                                  f"{e.strerror or e}") from None
        self.omap = omap
        self.reference = reference
        self.stage = stage
        self.title = title
        self.plot = plot
        self.flush_s = float(flush_s)
        try:
            self._tum = open(self.out / "trajectory.tum", "w", encoding="utf-8")
            self._hfh = open(self.out / "health.csv", "w", newline="", encoding="utf-8")
        except OSError as e:
            raise TrajectoryError(f"cannot write into {self.out}: {e.strerror or e}") from None
        self._csv = csv.writer(self._hfh)
        self._csv.writerow(HEALTH_COLUMNS)
        self._last_flush = time.monotonic()
        self.t_open = time.perf_counter()
        self.stamps: list[float] = []
        self.poses: list[tuple[float, float, float]] = []
        self.statuses: list[str] = []
        self.update_ms: list[float] = []
        self.stage_ms: dict[str, list[float]] = {}
        self.n_frames = self.n_updates = 0
        self.n_skipped = 0
        self.n_restored = 0
        self.notes: dict[str, int] = {}
        self.mirror_beams = self.beams_total = 0
        self.last: Estimate | None = None
        self.summary: dict | None = None
        # the run files: name -> [writer (None once stopped by an error), summary info, ms]
        self._sinks: dict[str, list] = {}
        ref = None
        if self.reference is not None:
            ref = (self.reference.stamps, self.reference.poses)
        if mcap:
            from .io.rosbag.runfile import RunFileWriter

            self._open_sink("run.mcap", lambda: RunFileWriter(self.out / "run.mcap",
                                                             frames=frames, reference=ref))
        if viz == "rerun":
            from .io.rerun_run import RerunRunWriter

            self._open_sink("run.rrd", lambda: RerunRunWriter(self.out / "run.rrd",
                                                             title=title, reference=ref))
        elif viz is not None:
            raise ValueError(f"unknown viz {viz!r} (choices: rerun)")

    def _open_sink(self, name: str, make) -> None:
        info = {"path": name}
        try:
            self._sinks[name] = [make(), info, []]
        except MclError as e:
            info["error"] = str(e)
            self._sinks[name] = [None, info, []]

    def _run_frame(self, scan_stamp, est, scan, odom, mount, particles) -> None:
        from . import runview as _rv
        from .types import LaserMount

        t = time.perf_counter()
        parts = folded = mirrors = None
        try:
            if est.updated:
                if particles is not None:
                    parts = _rv.subsample_particles(particles.poses)
                if self.stage is not None:
                    folded, mirrors = _rv.stage_view(self.stage, scan_stamp)
            frame = _rv.RunFrame(float(scan_stamp), est, scan, odom,
                                 mount if mount is not None else LaserMount(), parts, folded,
                                 mirrors)
        except Exception as e:  # the run files must not cost the run's other outputs
            for sink in self._sinks.values():
                self._stop_sink(sink, e)
            return
        t_frame = time.perf_counter() - t
        for sink in self._sinks.values():
            w = sink[0]
            if w is None:
                continue
            t = time.perf_counter()
            try:
                if self.omap is not None:
                    w.write_map(self.omap, scan_stamp)
                w.add(frame)
            except Exception as e:
                self._stop_sink(sink, e)
                continue
            sink[2].append((time.perf_counter() - t + t_frame) * 1e3)

    @staticmethod
    def _stop_sink(sink: list, e: BaseException) -> None:
        w, sink[0] = sink[0], None
        if w is None:
            return
        sink[1]["error"] = f"{type(e).__name__}: {e}"
        try:
            w.close()
        except Exception:
            pass

    # -- while running ---------------------------------------------------------------------
    def note(self, text: str) -> None:
        """Count a note (e.g. why a frame was skipped); the summary lists each with its count."""
        if text in self.notes or len(self.notes) < MAX_NOTES:
            self.notes[text] = self.notes.get(text, 0) + 1

    def add(self, scan_stamp: float, est: Estimate, n_beams: int = 0, scan=None, odom=None,
            mount=None, particles=None) -> None:
        """Record the estimate of one processed scan (see the module docstring; ``scan``,
        ``odom``, ``mount`` and ``particles`` are for run.mcap)."""
        if self.summary is not None:
            raise RuntimeError("RunRecorder.add after close")
        from .io.tum import write_tum_line

        h = est.health
        if h is not None and getattr(h, "skipped", ""):
            self.n_skipped += 1
            self.note(h.skipped)
            return
        if h is not None and getattr(h, "restored", False):
            self.n_restored += 1
            self.note("particle set was not finite: restored from the last good estimate")
        p = est.pose
        self.n_frames += 1  # counted before its rows are visible (the files are line-buffered)
        write_tum_line(self._tum, scan_stamp, p.x, p.y, p.yaw)
        status = h.status if h is not None else "uncertain"
        if h is not None:
            row = [_stamp(scan_stamp), status, _num(h.fit), _num(h.ess),
                   _num(h.cluster_weight), _num(h.cov_xx), _num(h.cov_yy), _num(h.cov_aa),
                   int(bool(est.updated)), int(h.details.get("beams_valid", -1)), h.reason]
        else:
            c = est.covariance
            row = [_stamp(scan_stamp), status, "nan", _num(est.ess), _num(est.cluster_weight),
                   _num(c[0, 0]), _num(c[1, 1]), _num(c[2, 2]), int(bool(est.updated)), -1,
                   "no health assessment"]
        self._csv.writerow(row)
        self.stamps.append(float(scan_stamp))
        self.poses.append((p.x, p.y, p.yaw))
        self.statuses.append(status)
        if est.updated:
            self.n_updates += 1
            self.update_ms.append(est.timing_ms.get("total", 0.0))
            for k, v in est.timing_ms.items():
                self.stage_ms.setdefault(k, []).append(v)
            self.mirror_beams += int(est.preprocess.get("mirror_beams", 0))
            self.beams_total += int(n_beams)
        self.last = est
        if self._sinks:
            self._run_frame(scan_stamp, est, scan, odom, mount, particles)
        now = time.monotonic()
        if now - self._last_flush >= self.flush_s:
            self._flush()
            self._last_flush = now

    def _flush(self) -> None:
        for fh in (self._tum, self._hfh):
            try:
                fh.flush()
            except (OSError, ValueError):
                pass

    # -- stopping ----------------------------------------------------------------------------
    def __enter__(self) -> RunRecorder:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.close(error=exc, interrupted=True)

    def close(self, error: BaseException | str | None = None, interrupted: bool = False,
              extra: dict | None = None) -> dict:
        """Finish the files; write summary.json (merged with ``extra``: nested dicts such as
        ``counts`` and ``timing`` are merged key by key), mirrors.json and trajectory.png.
        ``interrupted``: the run stopped before its end (signal, error). Returns the summary;
        a second call returns the first summary unchanged."""
        if self.summary is not None:
            return self.summary
        t_end = time.perf_counter()
        for fh in (self._tum, self._hfh):
            try:
                fh.close()
            except OSError:
                pass
        run_files = self._close_run_files()
        loop_s = t_end - self.t_open
        s: dict = {
            "interrupted": bool(interrupted),
            "counts": {"frames": self.n_frames, "updates": self.n_updates,
                       "skipped_frames": self.n_skipped, "restored_non_finite": self.n_restored,
                       "notes": [f"{k} (x{v})" for k, v in self.notes.items()]},
            "timing": {
                "update_ms_median": _percentile(self.update_ms, 50),
                "update_ms_p99": _percentile(self.update_ms, 99),
                "update_ms_mean": float(np.mean(self.update_ms)) if self.update_ms else None,
                "stage_ms_median": {k: _percentile(v, 50) for k, v in self.stage_ms.items()},
                "replay_s": loop_s,
                "scans_per_s": self.n_frames / loop_s if loop_s > 0 else None,
            },
            "mirror_beam_share": (self.mirror_beams / self.beams_total
                                  if self.beams_total else 0.0),
            "health": health_summary(self.stamps, self.statuses),
        }
        if "run.mcap" in run_files:
            s["run_file"] = run_files["run.mcap"]
        if "run.rrd" in run_files:
            s["rerun_file"] = run_files["run.rrd"]
        est = self.last
        if est is not None:
            s["final"] = {
                "stamp": est.stamp, "pose": {"x": est.pose.x, "y": est.pose.y,
                                             "yaw": est.pose.yaw},
                "covariance": est.covariance.tolist(), "converged": est.converged,
                "ess": est.ess, "n_particles": est.n_particles,
                "cluster_weight": est.cluster_weight, "n_clusters": est.n_clusters,
                "status": est.health.status if est.health is not None else None,
            }
        if self.stamps:
            s["duration_s"] = self.stamps[-1] - self.stamps[0]
            s["realtime_factor"] = (s["duration_s"] / loop_s) if loop_s > 0 else None
        st = np.asarray(self.stamps, dtype=np.float64)
        ps = np.asarray(self.poses, dtype=np.float64).reshape(-1, 3)
        if self.reference is not None and len(st) > 0:
            from .evaluation import evaluate
            from .trajectory import Trajectory

            try:
                s["ate"] = evaluate(Trajectory(st, ps), self.reference)
                s["ate_m"] = s["ate"]["ate_m"]
                s["ate_deg"] = s["ate"]["ate_deg"]
                s["fail_share"] = s["ate"]["fail_share"]
            except MclError as e:
                s["ate_error"] = str(e)
        if self.stage is not None:
            try:
                info = self.stage.summary()
            except Exception as e:  # a stage failing must not lose the summary
                info = None
                s["mirror_error"] = f"{type(e).__name__}: {e}"
            if info:
                s["mirror"] = {k: v for k, v in info.items() if k != "mirrors"}
                if "mirrors" in info:
                    (self.out / "mirrors.json").write_text(
                        json.dumps(jsonable(info["mirrors"]), indent=2))
        for k, v in (extra or {}).items():
            if isinstance(v, dict) and isinstance(s.get(k), dict):
                if k == "counts":  # the caller's counts first, the notes of both
                    notes = list(v.get("notes") or []) + s[k]["notes"]
                    s[k] = {**v, **s[k], "notes": notes}
                else:
                    s[k] = {**s[k], **v}
            else:
                s[k] = v
        if error is not None:
            s["error"] = str(error) if isinstance(error, str) else (
                str(error) or type(error).__name__)
        if self.plot and self.omap is not None and len(ps) > 0:
            try:
                self._plot(ps, s)
            except Exception as e:  # the summary matters more than the picture
                s["plot_error"] = f"{type(e).__name__}: {e}"
        (self.out / "summary.json").write_text(json.dumps(jsonable(s), indent=2,
                                                          allow_nan=False))
        self.summary = s
        return s

    def _close_run_files(self) -> dict:
        out = {}
        for name, (w, info, ms) in self._sinks.items():
            if w is not None:
                try:
                    w.close()
                except MclError as e:
                    info["error"] = str(e)
                if hasattr(w, "counts"):
                    info["messages"] = dict(w.counts)
            info["write_ms_median"] = _percentile(ms, 50)
            info["write_ms_p99"] = _percentile(ms, 99)
            info["write_s_total"] = float(sum(ms)) * 1e-3
            try:
                info["bytes"] = (self.out / name).stat().st_size
            except OSError:
                pass
            out[name] = info
        return out

    def _plot(self, ps: np.ndarray, s: dict) -> None:
        from .plotting import plot_trajectory

        ref = self.reference.poses if self.reference is not None else None
        h = s["health"]
        title = (f"{self.title + ': ' if self.title else ''}{self.n_frames} scans, lost "
                 f"{h['lost_share']:.1%}{' (interrupted)' if s['interrupted'] else ''}")
        plot_trajectory(self.omap, ps, self.out / "trajectory.png", reference=ref,
                        title=title, status=self.statuses)
