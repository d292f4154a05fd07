"""mirror_pre.growth: the zone beams beside a track, pruned to the beams that can reach it,
equal the full scan's."""

from __future__ import annotations

import numpy as np
import pytest
from kernel_inputs import N, scan_of, scene, step_options

from mirror_pre.bundles import ScanWork, scan_bundle
from mirror_pre.growth import zone_beams


@pytest.mark.parametrize("seed", range(4))
def test_zone_beams_pruned_equal_the_full_scan(seed):
    r, valid, segs, lx, ly = scene(seed)
    res = []
    opt = step_options(grow_m=1.0, fold_tol=0.08, max_incidence_deg=80.0,
                       normal_return_deg=2.5, max_bounces=3)["grow"]
    w = ScanWork(N, 1)
    z = w.zones
    for pruned in (True, False):  # the beams beam_span gives, all beams
        sb = scan_of(r, laser=(lx, ly), valid=valid)
        if not pruned:
            sb = scan_bundle(N, sb.u, sb.b0, sb.inc, False, False, N // 2, reuse=sb)
        m = zone_beams(sb.nb, segs[0], seed % 2 == 0, (segs[1:], -1), opt.nb, z.nb, 3)
        o = [z.beam, z.along, z.to_line, z.kind, z.reflected, z.measured]
        res.append((m, [a[3:3 + m].copy() for a in o]))
    assert res[0][0] == res[1][0]
    for a, b in zip(res[0][1], res[1][1]):
        assert np.array_equal(a[np.isfinite(a)] if a.dtype.kind == "f" else a,
                              b[np.isfinite(b)] if b.dtype.kind == "f" else b)
