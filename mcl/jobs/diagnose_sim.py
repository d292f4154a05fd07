"""The job behind ``mcl diagnose REAL --map MAP --sim SIM_RECORDING``: what the user's own
simulator leaves out relative to a real recording of the same run.

Both recordings are diagnosed against the map (:func:`mcl.jobs.diagnose.diagnose`, into
``out/real`` and ``out/sim``, each with its usual outputs), their fits are compared effect by
effect (:func:`mcl.diagnosis.against.compare_fits`) and the findings are applied to the
simulator's own scans, paired with the real ones by stamp or by pose, to show the fit improve
held out (:func:`mcl.diagnosis.against.improvement`).

Output in ``out_dir``: ``diagnosis.json`` (the usual shape: findings, rejected, fit {before,
after} (here: the real scans against the simulator's, held out, without / with the findings),
locate, notes, ...; plus ``"against": "recording"``, ``sim_fit`` (the simulator recording's
own fit against the map), ``fit_real``, ``pairing``, ``matched``, ``improvement``);
``report.md``; ``profile.yaml`` (what to add to the simulator); ``sim_fit.png``; ``real/`` and
``sim/`` (each recording's own diagnosis).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from ..diagnosis import against as ag
from ..diagnosis import against_report as rep
from ..diagnosis import pairing as pr
from ..diagnosis.model import Context
from ..diagnosis.residuals import MapCaster, make_observations
from ..errors import RecordingError, TrajectoryError
from ..maps import load_map
from .diagnose import diagnose, read_scans


def _read(recording, config, what: str) -> dict:
    """read_scans, reading a bag without odometry by its scans alone."""
    try:
        return read_scans(recording, config)
    except RecordingError as e:
        if config.recording.odom_source != "auto" or "no odometry" not in str(e):
            raise RecordingError(f"{what} recording: {e}") from None
        return read_scans(recording, config.replace(recording={"odom_source": "none"}))


def _observations(scans: dict, poses, what: str):
    from ..io.poses import read_poses

    ref = read_poses(poses, None)
    t = ref.stamps
    if len(t) < 2:
        raise TrajectoryError(f"the {what} poses {poses} hold fewer than two poses")
    st = scans["stamps"]
    if t[-1] < st[0] or t[0] > st[-1]:
        raise TrajectoryError(f"the {what} poses ({t[0]:.3f} .. {t[-1]:.3f} s) do not overlap "
                              f"the {what} recording ({st[0]:.3f} .. {st[-1]:.3f} s) in time")
    return make_observations(st, scans["ranges"], scans["bearings"], scans["mount"],
                             scans["range_min"], scans["range_max"], t, ref.poses,
                             scans["has_odometry"], scans["time_increment"])


def diagnose_sim(recording, map_path, out_dir, sim, poses=None, sim_poses=None,
                 pair: str | None = None, initial_pose=None, config=None,
                 nominal_sigma: float = 0.01, progress=None, fits: tuple | None = None
                 ) -> dict:
    """Diagnose ``recording`` against the simulator recording ``sim`` (see the module
    docstring). ``poses``: reference poses of the real base (None: localize it, as ``mcl
    diagnose`` does); ``sim_poses``: the poses the simulator rendered its recording at
    (required: none of the recording formats we read carries ground truth); ``pair``:
    "stamp", "pose" or None (by stamp when the stamps overlap and the poses agree, else by
    pose). ``fits``: (real diagnosis, simulator diagnosis) already made by
    :func:`mcl.jobs.diagnose.diagnose` on these recordings with these poses, to reuse."""
    from ..config import Config

    t0 = time.perf_counter()
    config = config or Config()
    if sim_poses is None:
        raise TrajectoryError(f"the simulator recording {sim} carries no poses (the recording "
                              f"formats hold no ground truth); give --sim-poses with the poses "
                              f"your simulator rendered it at (TUM)")
    if pair not in (None, "stamp", "pose"):
        raise ValueError(f"--pair {pair!r}: stamp or pose")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    omap = load_map(map_path)
    real_sc = _read(recording, config, "real")
    sim_sc = _read(sim, config, "simulator")
    beams = pr.match_bearings(real_sc["bearings"], sim_sc["bearings"])
    notes = [beams.note] if beams.note else []
    if abs(real_sc["range_max"] - sim_sc["range_max"]) > 0.05:
        notes.append(f"the scanners' range_max differ (real {real_sc['range_max']:.1f} m, "
                     f"simulator {sim_sc['range_max']:.1f} m)")
    sim_obs = _observations(sim_sc, sim_poses, "simulator")
    real_obs = None
    if poses is not None:  # pair first: a pair that does not overlap fails before the fits
        real_obs = _observations(real_sc, poses, "real")
        pairing = pr.pair_scans(real_obs, sim_obs, pair)
    if fits is not None:
        real_doc, sim_doc = fits
    else:
        real_doc = diagnose(recording, map_path, out / "real", poses=poses,
                            initial_pose=initial_pose, config=config,
                            nominal_sigma=nominal_sigma, progress=progress)
        sim_doc = diagnose(sim, map_path, out / "sim", poses=sim_poses, config=config,
                           nominal_sigma=nominal_sigma, progress=progress)
    if real_obs is None:
        loc = out / "real" / "localize" / "trajectory.tum"
        real_obs = _observations(real_sc, loc, "real (localized)")
        pairing = pr.pair_scans(real_obs, sim_obs, pair)
    notes += pairing.notes
    cmp = ag.compare_fits(real_doc, sim_doc, nominal_sigma)
    for f in cmp.findings:
        f["explanation"] = rep.sentence(f)
    caster = MapCaster(omap)
    ctx_r = Context(real_obs, caster, nominal_sigma=nominal_sigma)
    ctx_s = Context(sim_obs, caster, nominal_sigma=nominal_sigma)
    imp = ag.improvement(ctx_r, ctx_s, pairing, beams, cmp)
    plot = imp.pop("plot")
    nf = next((f for f in cmp.findings if f["effect"] == "noise"), None)
    if nf is not None:
        # noise is a spread, not a shift: its check is the spread of the pair residual
        # real - simulator, sqrt(sr^2 + ss^2) for independent noise; the simulator as is
        # claims the real sensor spreads like itself (sqrt(2) ss)
        sr, ss = nf["real"]["sigma_m"], nf["simulator"]["sigma_m"]
        imp["spread"].update(predicted_by_simulator_m=float(np.sqrt(2.0) * ss),
                             predicted_with_finding_m=float(np.hypot(sr, ss)))
    figs = rep.improvement_figure(out, plot)
    for sub, d in (("real", real_doc), ("sim", sim_doc)):
        figs += [f"{sub}/{n}" for n in d.get("figures", []) if (out / sub / n).is_file()]
    prof = rep.profile(cmp.findings, str(recording), str(sim))
    rep.write_profile(prof, out / "profile.yaml")
    rejected = [{"effect": m["effect"], "parameters": m.get("real", {}),
                 "heldout_gain_per_beam": 0.0, "heldout_gain_per_fold": [],
                 "reason": "present in both recordings alike: "
                           + m.get("note", "the fits agree within their uncertainties")}
                for m in cmp.matched]
    applied = {f["effect"]: f["parameters"] for f in cmp.findings}
    fit = {"before": {**imp["before"], "sigma_m": imp["spread"]["pair_residual_sigma_before_m"],
                      "effects": {}},
           "after": {**imp["after"], "sigma_m": imp["spread"]["pair_residual_sigma_after_m"],
                     "effects": applied}}
    doc = {"against": "recording", "findings": cmp.findings, "rejected": rejected,
           "fit": fit, "locate": real_doc.get("locate", {}),
           "notes": notes + cmp.notes + [f"real: {n}" for n in real_doc.get("notes", [])],
           "folds": imp["folds"], "nominal_sigma_m": nominal_sigma,
           "margin": real_doc.get("margin"),
           "recording": str(recording), "sim_recording": str(sim), "map": str(map_path),
           "poses_source": real_doc.get("poses_source", str(poses)),
           "sim_poses_source": f"reference {sim_poses}",
           "scans": real_obs.n_scans, "beams_per_scan": real_obs.n_beams,
           "rounds": real_doc.get("rounds", []),
           "sim_fit": {"before": sim_doc["fit"]["before"], "after": sim_doc["fit"]["after"],
                       "findings": sim_doc["findings"], "rejected": sim_doc["rejected"],
                       "recording": str(sim), "scans": sim_doc.get("scans")},
           "fit_real": real_doc["fit"], "real_findings": real_doc["findings"],
           "matched": cmp.matched, "pairing": pairing.summary(), "improvement": imp,
           "profile": str(out / "profile.yaml"), "figures": figs}
    doc["wall_s"] = time.perf_counter() - t0
    from ..jsonutil import jsonable

    (out / "diagnosis.json").write_text(json.dumps(jsonable(doc), indent=2, allow_nan=False))
    (out / "report.md").write_text(rep.markdown(doc, figs))
    return doc


__all__ = ["diagnose_sim"]
