"""run.mcap of a run with the mirror stage (the corridor mirror scene): the tracked mirrors
on /mirrors are those of mirrors.json, the folded beams on /mirror_beams those the stage
counted, before and after, in the base frame."""

from __future__ import annotations

import json
import math

import numpy as np
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

TS = get_typestore(Stores.ROS2_HUMBLE)


def _messages(path, topics):
    out = {t: [] for t in topics}
    with Reader(path) as r:
        cons = [c for c in r.connections if c.topic in topics]
        for c, t, raw in r.messages(connections=cons):
            out[c.topic].append((t, TS.deserialize_cdr(raw, c.msgtype)))
    return out


def test_run_mcap_holds_the_stage_mirrors_and_folded_beams(corridor_localized):
    out, res = corridor_localized
    got = _messages(out / "run.mcap", ["/mirrors", "/mirror_beams", "/diagnostics"])
    # the last /mirrors is the tracks at the end: mirrors.json
    mirrors = {m["id"]: m for m in json.loads((out / "mirrors.json").read_text())}
    last = got["/mirrors"][-1][1].markers
    assert last[0].action == 3  # DELETEALL first
    segs = {m.id: m for m in last if m.ns == "mirrors"}
    assert set(segs) == set(mirrors)
    for i, m in mirrors.items():
        p = segs[i].points
        assert math.hypot(p[0].x - m["p1"][0], p[0].y - m["p1"][1]) < 1e-9
        assert math.hypot(p[1].x - m["p2"][0], p[1].y - m["p2"][1]) < 1e-9
        band = [b for b in last if b.ns == "mirror_band_2sigma" and b.id == i][0]
        # the band lies around the line, within a few sigma of rho
        a, rho = m["alpha"], m["rho"]
        d = np.array([q.x * math.cos(a) + q.y * math.sin(a) - rho for q in band.points])
        assert np.all(np.abs(d) > 0) and np.abs(d).max() < 0.5
    # folded beams: at most as many "before" points as the stage folded (those with a return;
    # a folded beam without a return before or a range after has nothing to draw), all in
    # the base frame, and "after" points where the stage put a return
    folded = {t: int(dict((v.key, v.value) for v in m.status[0].values)["mirror_beams"])
              for t, m in got["/diagnostics"]}
    n_with = 0
    for t, msg in got["/mirror_beams"]:
        pts = {m.ns: len(m.points) for m in msg.markers if m.ns}
        assert pts.get("folded_before", 0) <= folded[t] and pts.get("folded_after", 0) <= folded[t]
        assert all(m.header.frame_id == "base_link" for m in msg.markers)
        n_with += bool(pts)
    assert n_with > 100  # the corridor run folds on a few hundred scans
