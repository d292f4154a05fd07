"""Issue 14 part 2 on a short slice of a real log: fr079 with its big room's south wall made a
mirror by mcl.sim.inject.inject_mirror (tests/mirror_pre/real_cases.py; the whole logs are in
benchmarks/bench_mirror_real.py, figures in docs/mirrors.md). Asserts what the stage achieves
there now: the mirror confirmed on the right line (angle within the 0.5 deg target), no false
mirror, tracking kept, most mirror images folded, few other beams. The endpoint target
(RMSE <= 0.08 m) is not met on real data yet: one end grows ~0.15 m beyond the true end on
this slice (0.33 m on the whole log; docs/mirrors.md), so the bound here is a regression
bound, not the target."""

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
    assert r["endpoint_rmse_m"] <= 0.12  # regression bound; the target is 0.08 m
    assert r["caught_share"] >= 0.4 and r["wrong_share"] <= 0.005
    assert r["fail_with"] == 0.0 and r["ate_with_m"] <= 0.05
