"""The mirror stage through its interface (mcl.preprocess): plain arrays in, corrected ranges
and a report out, on the synthetic room of conftest.Room (a 2 m mirror in the upper wall)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from mirror_pre import MirrorConfigError, load_mirrors, make_stage, save_mirrors

COV = np.diag([0.02 ** 2, 0.02 ** 2, math.radians(1.0) ** 2])


def drive(stage, room, n=8, start=(-0.6, 0.0, 0.0), step=(0.15, 0.0, 0.08)):
    """Feed ``n`` scans along a short path; returns [(ranges, out, report, mirror_mask)]."""
    res = []
    for k in range(n):
        pose = np.array(start) + k * np.array(step)
        r, b, mb = room.scan(pose)
        out, rep = stage.process(r, b, np.zeros(2), pose, COV, room.score, float(k))
        res.append((r, out, rep, mb, pose, b))
    return res


@pytest.fixture()
def noisy_room():
    from conftest import Room

    return Room(noise=0.005, seed=4)


def test_report_and_summary_format(noisy_room):
    st = make_stage({})
    res = drive(st, noisy_room)
    for r, out, rep, _mb, _, _ in res:
        assert out.shape == r.shape and out.dtype == np.float64
        for key in ("mirror_beams", "candidates", "verified", "tracks", "confirmed"):
            assert isinstance(rep[key], int)
        assert rep["mirror_beams"] == int(np.sum(out != r))
        json.dumps(rep)
    s = st.summary()
    json.dumps(s)
    assert len(s["mirrors"]) == 1
    m = s["mirrors"][0]
    assert set(("p1", "p2", "alpha", "rho", "cov", "confirmed", "n_scans")) <= set(m)
    assert m["confirmed"] is True and m["n_scans"] == 8
    assert np.asarray(m["cov"]).shape == (2, 2)
    xs = sorted([m["p1"][0], m["p2"][0]])
    assert xs[0] == pytest.approx(-1.0, abs=0.06) and xs[1] == pytest.approx(1.0, abs=0.06)
    assert m["p1"][1] == pytest.approx(3.0, abs=0.01) and m["p2"][1] == pytest.approx(3.0, abs=0.01)
    # the normal points away from where the robot saw the mirror (the phantom side)
    assert math.sin(m["alpha"]) * 3.0 - m["rho"] == pytest.approx(0.0, abs=0.02)
    assert math.sin(m["alpha"]) > 0.99


def test_surface_mode_folds_mirror_beams_onto_the_mirror(noisy_room):
    st = make_stage({"fold": "surface"})
    res = drive(st, noisy_room)
    for r, out, _rep, mb, pose, b in res[3:]:
        changed = out != r
        assert np.array_equal(changed, mb)
        # the folded returns lie on the mirror line y = 3 (map frame)
        ang = pose[2] + b[changed]
        y = pose[1] + out[changed] * np.sin(ang)
        assert np.allclose(y, 3.0, atol=0.03)
        assert np.all(np.isfinite(out[changed]))


@pytest.mark.parametrize("source", ["scan", "track"])
def test_surface_where_this_scan_did_not_measure_the_mirror(noisy_room, source):
    """Once confirmed, the mirror is measured only every 1000th scan here: the beams that
    cross it are still folded, to the tracked surface (surface_from track) or dropped
    (surface_from scan: a surface placed from the track and the predicted pose is no
    measurement)."""
    st = make_stage({"surface_from": source, "mature_scans": 1, "measure_every": 1000})
    res = drive(st, noisy_room, n=12)
    assert st.summary()["mirrors"][0]["confirmed"]
    skipped = [x for x in res[6:] if x[2]["verified"] == 0 and x[3].any()]
    assert skipped
    for _r, out, rep, mb, pose, b in skipped:
        assert rep["mirror_beams"] == int(mb.sum())
        if source == "scan":
            assert np.all(np.isnan(out[mb]))
        else:
            y = pose[1] + out[mb] * np.sin(pose[2] + b[mb])
            assert np.allclose(y, 3.0, atol=0.03)


def test_drop_mode_drops_them(noisy_room):
    st = make_stage({"fold": "drop"})
    res = drive(st, noisy_room)
    for r, out, rep, mb, _, _ in res[3:]:
        assert np.array_equal(np.isnan(out), mb | np.isnan(r))
        assert rep["mirror_beams"] == int(mb.sum())


def test_reflect_mode_moves_returns_to_their_true_place(noisy_room):
    st = make_stage({"fold": "reflect"})
    res = drive(st, noisy_room)
    r, out, rep, mb, pose, b = res[-1]
    # mirror beams get the surface; beams pointing at the reflected places (the lower wall)
    # keep what they saw or get the nearer, re-rendered return: nothing is farther than before
    assert np.all(np.isfinite(out[mb]))
    other = ~mb & np.isfinite(r)
    assert np.all(out[other] <= r[other] + 1e-9)
    ang = pose[2] + b[mb]
    assert np.allclose(pose[1] + out[mb] * np.sin(ang), 3.0, atol=0.03)


def test_known_mirrors_fold_from_the_first_scan(noisy_room, tmp_path):
    f = save_mirrors([{"p1": [-1.0, 3.0], "p2": [1.0, 3.0], "confirmed": True}],
                     tmp_path / "m.json")
    st = make_stage({"known_mirrors": str(f)})
    r, b, mb = noisy_room.scan((0.2, 0.5, 0.3))
    out, rep = st.process(r, b, np.zeros(2), np.array([0.2, 0.5, 0.3]), COV,
                          noisy_room.score, 0.0)
    assert rep["mirror_beams"] == int(mb.sum()) > 0
    assert st.summary()["mirrors"][0]["known"] is True
    st.reset()
    assert len(st.tracker.tracks) == 1  # known mirrors stay


def test_mirrors_json_round_trip(noisy_room, tmp_path):
    st = make_stage({})
    drive(st, noisy_room)
    p = save_mirrors(st.summary()["mirrors"], tmp_path / "mirrors.json")
    specs = load_mirrors(p)
    assert len(specs) == 1 and specs[0].confirmed and specs[0].cov is not None
    st2 = make_stage({"known_mirrors": str(p)})
    seg = st2.tracker.segments("confirmed")
    assert seg.shape == (1, 4)


def test_reset_forgets_tracks(noisy_room):
    st = make_stage({})
    drive(st, noisy_room, n=4)
    assert st.tracker.tracks
    st.reset()
    assert not st.tracker.tracks


def test_uncertain_pose_pauses_detection(noisy_room):
    st = make_stage({})
    r, b, mb = noisy_room.scan((0.0, 0.0, 0.0))
    big = np.diag([1.0, 1.0, 0.5])
    out, rep = st.process(r, b, np.zeros(2), np.zeros(3), big, noisy_room.score, 0.0)
    assert rep["candidates"] == 0 and np.array_equal(out, r, equal_nan=True)
    assert st.summary()["scans_skipped_uncertain_pose"] == 1


@pytest.mark.parametrize("text,problem", [
    ("not json", "not valid JSON"),
    ('{"walls": []}', "'mirrors' list"),
    ("42", "list of mirrors"),
    ('[{"p2": [0, 1]}]', "has no 'p1'"),
    ('[{"p1": [0, 1], "p2": [0, 1]}]', "coincide"),
    ('[{"p1": [0, "a"], "p2": [1, 1]}]', "two finite numbers"),
    ('[{"p1": [0, 0], "p2": [1, 0], "cov": [[1, 0], [0, -1]]}]', "positive definite"),
    ('[{"p1": [0, 0], "p2": [1, 0], "cov": [1, 2]}]', "2x2"),
    ('[{"p1": [0, 0], "p2": [1, 0], "alpha": 0.0, "rho": 5.0}]', "do not lie on the line"),
    ('[{"p1": [0, 0], "p2": [1, 0], "confirmed": "yes"}]', "confirmed"),
])
def test_malformed_mirrors_file_is_a_clear_error(tmp_path, text, problem):
    f = tmp_path / "bad.json"
    f.write_text(text)
    with pytest.raises(MirrorConfigError) as e:
        make_stage({"known_mirrors": str(f)})
    assert str(f) in str(e.value) and problem in str(e.value)


def test_missing_mirrors_file(tmp_path):
    with pytest.raises(MirrorConfigError, match="cannot read"):
        make_stage({"known_mirrors": str(tmp_path / "nope.json")})


def test_truth_json_is_a_mirrors_file(corridor_bag):
    specs = load_mirrors(corridor_bag.truth_json)
    assert len(specs) == 1 and specs[0].p1 == (10.0, 2.4)


def test_figures(noisy_room, tmp_path):
    from mirror_pre.plotting import plot_mirror_map, plot_scan

    st = make_stage({})
    res = drive(st, noisy_room)
    img = np.full((60, 80, 3), 255, dtype=np.uint8)
    m = st.summary()["mirrors"]
    p = plot_mirror_map(tmp_path / "map.png", img, [-4, 4, -3, 3], m,
                        np.array([r[4][:2] for r in res]),
                        truth_mirrors=[{"p1": [-1, 3], "p2": [1, 3]}], title="room")
    r, out, _, mb, pose, b = res[-1]
    q = plot_scan(tmp_path / "scan.png", r, out, b, (0.0, 0.0), pose, m, mirror_truth=mb)
    assert p.stat().st_size > 5000 and q.stat().st_size > 5000
