"""Issue 14 part 2 on a short slice of a real log: fr079 with its big room's south wall made a
mirror by mcl.sim.inject.inject_mirror (tests/mirror_pre/real_cases.py; the whole logs are in
benchmarks/bench_mirror_real.py, figures in docs/mirrors.md). Asserts the targets there: the
mirror confirmed on the right line (angle within 0.5 deg), its ends within the 0.08 m RMSE
target (no end beyond 0.12 m), no false mirror, tracking kept, most mirror images folded, few
other beams; and the ends again with another random_seed of the particle filter (the ends
must not hang on one particle trajectory: the stage runs on the predicted pose, a few degrees
off in yaw while the robot turns, and places the ends on the wall the scan measures)."""

from __future__ import annotations

import pytest
import real_cases as R

pytestmark = pytest.mark.skipif(not R.available("fr079_room"), reason="fr079 not found")


@pytest.fixture(scope="module")
def room_case():
    return R.run_case("fr079_room", R.CASES["fr079_room"][3])


def test_injected_mirror_on_real_data_is_found(room_case):
    r = room_case
    assert r["scans_with_mirror"] > 200 and r["rerange_beams"] > 10000
    assert r["matched"] == 1 and r["false"] == 0, r["false_estimates"]
    assert r["angle_deg"] <= 0.5
    assert r["endpoint_rmse_m"] <= 0.08, r["endpoint_errors_m"]  # measured 0.024
    assert max(r["endpoint_errors_m"]) <= 0.12, r["endpoint_errors_m"]
    assert r["caught_share"] >= 0.4 and r["wrong_share"] <= 0.005
    assert r["fail_with"] == 0.0 and r["ate_with_m"] <= 0.05


def test_injected_mirror_ends_with_another_seed():
    """The same slice tracked with random_seed 2 (the stage only): measured 0.051 m."""
    from mirror_pre.evaluation import mirror_errors

    case = R.make_case("fr079_room", R.CASES["fr079_room"][3])
    w = R.localize_frames(case.frames, case.omap, case.mount, case.reference, True, seed=2)
    x1, y1, x2, y2 = case.segment
    err = mirror_errors(w.stage.summary()["mirrors"], [{"p1": [x1, y1], "p2": [x2, y2]}])
    assert err["matched"] == 1 and err["false"] == 0
    assert err["endpoint_rmse_m"] <= 0.08, err["per_mirror"]
    assert err["angle_rmse_deg"] <= 0.5
