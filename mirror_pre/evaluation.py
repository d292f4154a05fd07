"""Mirror estimates against ground truth, and the beams the stage folded against the per-beam
truth of a simulation. Plain arrays and dicts in, JSON-ready dicts out.

* :func:`mirror_errors`: each true mirror ({p1, p2}) is matched to the confirmed estimate that
  overlaps it most along the same line (angle within 10 deg, ends within 0.5 m of the true
  line); endpoint errors pair the ends the cheaper way round. ``endpoint_rmse_m`` is the RMS
  over all matched ends, ``angle_rmse_deg`` over the matched mirrors; ``missed`` true mirrors
  have no estimate, ``false`` confirmed estimates match no true mirror.
* :func:`beam_shares`: ``caught`` = folded mirror-image beams / mirror-image beams (beams that
  reflected at least once: bounces > 0), ``wrong`` = folded beams that are not mirror images /
  all beams that are not, and ``wrong_of_folded`` = the same over the folded beams (beams that
  returned from a mirror's own surface are left out of both, see there).
"""

from __future__ import annotations

import math

import numpy as np


def _seg(m) -> tuple[np.ndarray, np.ndarray]:
    if isinstance(m, dict):
        return np.asarray(m["p1"], dtype=float), np.asarray(m["p2"], dtype=float)
    m = np.asarray(m, dtype=float).reshape(-1)
    return m[:2], m[2:4]


def _angle(p1, p2) -> float:
    return math.atan2(p2[1] - p1[1], p2[0] - p1[0])


def _line_angle_diff(a: float, b: float) -> float:
    d = abs((a - b + math.pi) % (2 * math.pi) - math.pi)
    return min(d, math.pi - d)


def mirror_errors(estimates: list, truth: list, confirmed_only: bool = True,
                  max_angle_deg: float = 10.0, max_dist: float = 0.5) -> dict:
    est = [e for e in estimates if not confirmed_only or e.get("confirmed", True)]
    used: set[int] = set()
    rows = []
    end_sq: list[float] = []
    ang_sq: list[float] = []
    for ti, t in enumerate(truth):
        t1, t2 = _seg(t)
        ta = _angle(t1, t2)
        tl = float(np.linalg.norm(t2 - t1))
        u = (t2 - t1) / tl
        nrm = np.array([-u[1], u[0]])
        best, best_ov = None, 0.0
        for ei, e in enumerate(est):
            e1, e2 = _seg(e)
            if _line_angle_diff(_angle(e1, e2), ta) > math.radians(max_angle_deg):
                continue
            if max(abs((e1 - t1) @ nrm), abs((e2 - t1) @ nrm)) > max_dist:
                continue
            s = sorted(((e1 - t1) @ u, (e2 - t1) @ u))
            ov = min(s[1], tl) - max(s[0], 0.0)
            if ov > best_ov:
                best, best_ov = ei, ov
        if best is None:
            rows.append({"truth": ti, "estimate": None})
            continue
        used.add(best)
        e1, e2 = _seg(est[best])
        a = [float(np.linalg.norm(e1 - t1)), float(np.linalg.norm(e2 - t2))]
        b = [float(np.linalg.norm(e1 - t2)), float(np.linalg.norm(e2 - t1))]
        errs = a if sum(v * v for v in a) <= sum(v * v for v in b) else b
        dang = math.degrees(_line_angle_diff(_angle(e1, e2), ta))
        end_sq += [v * v for v in errs]
        ang_sq.append(dang * dang)
        rows.append({"truth": ti, "estimate": best, "endpoint_errors_m": errs,
                     "angle_error_deg": dang, "length_m": float(np.linalg.norm(e2 - e1)),
                     "true_length_m": tl,
                     "normal_offset_m": float(0.5 * ((e1 - t1) @ nrm + (e2 - t1) @ nrm))})
    false = [i for i in range(len(est)) if i not in used]
    return {
        "endpoint_rmse_m": math.sqrt(sum(end_sq) / len(end_sq)) if end_sq else None,
        "angle_rmse_deg": math.sqrt(sum(ang_sq) / len(ang_sq)) if ang_sq else None,
        "matched": len(ang_sq), "missed": len(truth) - len(ang_sq), "false": len(false),
        "false_estimates": [est[i] for i in false], "per_mirror": rows,
    }


def beam_shares(folded: np.ndarray, bounces: np.ndarray,
                first_material: np.ndarray | None = None, mirror_code: int = 2) -> dict:
    """``folded``, ``bounces`` (and ``first_material``): (scans, beams) for the scans the
    stage processed. Mirror-image beams: bounces > 0. With ``first_material``, the beams that
    met a mirror first but came straight back (its surface seen head-on: bounces == 0) are
    neither required nor wrong (folding them changes nothing: they return from the
    surface) and are left out of both shares."""
    folded = np.asarray(folded, dtype=bool)
    mirror = np.asarray(bounces) > 0
    neutral = np.zeros_like(mirror)
    if first_material is not None:
        neutral = (np.asarray(first_material) == mirror_code) & ~mirror
    other = ~mirror & ~neutral
    n_m = int(mirror.sum())
    n_o = int(other.sum())
    n_f = int(folded.sum())
    caught = int((folded & mirror).sum())
    wrong = int((folded & other).sum())
    return {"mirror_beams": n_m, "other_beams": n_o, "neutral_beams": int(neutral.sum()),
            "folded": n_f, "caught": caught, "wrong": wrong,
            "caught_share": caught / n_m if n_m else None,
            "wrong_share": wrong / n_o if n_o else 0.0,
            "wrong_of_folded": wrong / n_f if n_f else 0.0,
            "scans": int(folded.shape[0]) if folded.ndim == 2 else 0}
