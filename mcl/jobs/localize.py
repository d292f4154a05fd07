"""``mcl localize``: replay a recording through the localizer and write its results.

Output of ``localize`` in ``out_dir`` (the CLI contract):
``trajectory.tum`` (one line per processed scan, base pose in the map frame) and
``health.csv`` (one row per processed scan), both streamed so a run that stops keeps what it
wrote, ``summary.json``, ``config.yaml`` (the effective config), ``trajectory.png`` (coloured by
health status); with a stage that reports mirrors, ``mirrors.json`` (mcl.recorder.RunRecorder
writes all but config.yaml). However the run stops (end of the recording, a broken recording,
SIGINT / SIGTERM, an error) summary.json and the plot are written, with ``interrupted: true``
and the counts so far when it did not reach the end.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..config import Config, dump_config
from ..errors import ConfigError, MclError, RecordingError
from ..localizer import Localizer
from ..maps import OccupancyMap, load_map
from ..recording import compensate_latency
from ..types import Pose2D

Progress = Callable[[int, int | None], None]


@dataclass
class LocalizeResult:
    summary: dict
    stamps: np.ndarray
    poses: np.ndarray  # (n, 3) map-frame base poses
    error: MclError | None = None  # set when the recording broke off mid-way


def make_stage(config: Config, enabled: bool):
    """The preprocessing stage for a run (a :class:`mcl.preprocess.ScanStage`): the mirror
    stage when enabled, else the null stage. A mirror stage that fails to import is a
    :class:`mcl.errors.StageError` (an import bug must not turn the feature off silently)."""
    from ..errors import StageError
    from ..preprocess import NoPreprocessing, require_stage

    if not enabled:
        return NoPreprocessing()
    try:
        from mirror_pre import make_stage as make_mirror_stage
    except ImportError as e:
        raise StageError(f"the mirror stage was asked for but mirror_pre cannot be imported: "
                         f"{type(e).__name__}: {e}") from e
    try:
        return require_stage(make_mirror_stage(config.mirror))
    except ValueError as e:
        raise ConfigError(f"mirror section: {e}") from None


def localize(recording: str | Path, map_path: str | Path, out_dir: str | Path,
             config: Config | None = None, initial_pose: Pose2D | None = None,
             global_localization: bool = False, gt: str | Path | None = None,
             mirror: bool = True, config_path: str | None = None,
             progress: Progress | None = None, omap: OccupancyMap | None = None,
             mcap: bool = False, viz: str | None = None) -> LocalizeResult:
    """Replay ``recording`` against the map and write the results into ``out_dir``.

    Initialisation: ``initial_pose`` (map frame) if given, else global localization (also
    when ``global_localization`` is set). Raises MclError subclasses on bad input; when the
    recording breaks off mid-way the results so far are written first and the error is
    returned in ``LocalizeResult.error`` (the CLI exits non-zero). ``mcap``: also write
    ``run.mcap``, the run for Foxglove / RViz / evo (:mod:`mcl.io.rosbag.runfile`); ``mcl
    localize`` does unless ``--no-mcap``, off by default here so that each job built on
    localize (ab, batch, diagnose) chooses. ``viz`` "rerun": also ``run.rrd``
    (:mod:`mcl.io.rerun_run`; ConfigError when rerun-sdk is absent).
    """
    from ..io import open_recording
    from ..io.poses import pose_file_kind, read_poses

    t_start = time.perf_counter()
    if viz == "rerun":
        from ..io.rerun_run import require_rerun

        require_rerun()  # before any work: a clear error when rerun-sdk is not installed
    elif viz is not None:
        raise ConfigError(f"unknown viz '{viz}' (choices: rerun)")
    config = config or Config()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    omap = omap or load_map(map_path)
    if gt is not None:
        pose_file_kind(gt)  # fail early on a missing or malformed reference
    stage = make_stage(config, mirror)
    t_map = time.perf_counter()
    rec = open_recording(recording, config.recording)
    # A TUM reference is of the base; a radish reference is of the laser (moved to the base).
    reference = read_poses(gt, rec.laser_mount) if gt is not None else None
    loc = Localizer(omap, config, rec.laser_mount, stage)
    t_ready = time.perf_counter()
    if initial_pose is not None and not global_localization:
        loc.set_pose(initial_pose)
        init = "pose"
    else:
        loc.start_global()
        init = "global"
    dump_config(config, out / "config.yaml")

    from ..recorder import RunRecorder

    recorder = RunRecorder(out, omap, reference=reference, stage=stage,
                           title=Path(str(recording)).name, mcap=mcap, viz=viz)
    error: MclError | None = None
    stop: BaseException | None = None
    finished = False
    total = rec.n_scans_hint
    n_frames = 0
    with rec, _signals_raise():
        try:
            for frame in compensate_latency(rec.frames(), config.recording.scan_latency):
                est = loc.update(frame.odom, frame.scan)
                recorder.add(frame.scan.stamp, est, n_beams=frame.scan.n_beams,
                             scan=frame.scan, odom=frame.odom, mount=rec.laser_mount,
                             particles=loc.particles)
                n_frames += 1
                if progress is not None:
                    progress(n_frames, total)
            finished = True
        except RecordingError as e:
            error = e
        except BaseException as e:  # signal, a localizer error, a bug: write what we have
            stop = e
    t_end = time.perf_counter()
    extra: dict = {
        "recording": str(recording),
        "source": rec.source,
        "scan_topic": rec.scan_topic,
        "laser_mount": {"x": rec.laser_mount.x, "y": rec.laser_mount.y,
                        "yaw": rec.laser_mount.yaw, "upside_down": rec.laser_mount.upside_down},
        "map": str(map_path),
        "config_path": str(out / "config.yaml"),
        "config_source": config_path,
        "init": init,
        "seed_used": loc.config.particle_filter.random_seed,  # resolved (negative: entropy)
        "preprocessing": stage.name,
        "counts": rec.stats.to_dict(),
        "timing": {"map_load_s": t_map - t_start, "startup_s": t_ready - t_start,
                   "wall_s": t_end - t_start},
    }
    if isinstance(stop, RunInterrupted):
        extra["signal"] = stop.signal_name
    why = error if error is not None else stop
    if isinstance(why, KeyboardInterrupt) and not isinstance(why, RunInterrupted):
        why = "interrupted (SIGINT)"
    elif isinstance(why, RunInterrupted):
        why = f"interrupted ({stop.signal_name})"
    summary = recorder.close(error=why, interrupted=not finished, extra=extra)
    if stop is not None:
        raise stop
    st = np.asarray(recorder.stamps)
    ps = np.asarray(recorder.poses).reshape(-1, 3)
    return LocalizeResult(summary, st, ps, error)


class RunInterrupted(KeyboardInterrupt):
    """SIGTERM (or SIGHUP) during a run: raised in the main thread so the results are
    completed; ``signum`` the signal (the CLI exits 128 + signum)."""

    def __init__(self, signum: int) -> None:
        import signal

        super().__init__(signum)
        self.signum = int(signum)
        self.signal_name = signal.Signals(signum).name


class _signals_raise:
    """Within the block, SIGTERM and SIGHUP raise RunInterrupted and SIGINT KeyboardInterrupt
    (Python's own handler, whatever handler the process had set: a host that swallows SIGINT
    would otherwise lose the run's outputs); the previous handlers are restored after. Does
    nothing outside the main thread (signal handlers can only be set there)."""

    def __enter__(self):
        import signal
        import threading

        self._old = {}
        if threading.current_thread() is not threading.main_thread():
            return self

        def handler(signum, _frame):
            raise RunInterrupted(signum)

        for sig, h in ((signal.SIGTERM, handler), (getattr(signal, "SIGHUP", None), handler),
                       (signal.SIGINT, signal.default_int_handler)):
            if sig is None:
                continue
            try:
                self._old[sig] = signal.signal(sig, h)
            except (ValueError, OSError):
                pass
        return self

    def __exit__(self, *exc) -> None:
        import signal

        for sig, old in self._old.items():
            signal.signal(sig, old)
