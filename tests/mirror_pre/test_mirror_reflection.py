"""mirror_pre.reflection (method step 2): the candidates' returns reflected across their lines,
against the geometry of the room and a NumPy reference."""

from __future__ import annotations

import numpy as np
from kernel_inputs import gaps_of, mirror_gap, reflections, scan_of, step_options

from mirror_pre.reflection import batch_reflect


def test_reflection_lands_on_the_real_room(room):
    r, b, mb = room.scan((0.0, 0.0, 0.0))
    gaps, v = gaps_of(r, b)
    (i, ju), _ = mirror_gap(gaps, mb, r.size)
    refl = reflections(360)
    off = np.empty(2, np.int64)
    m = batch_reflect(scan_of(r, b, valid=v).nb,
                      (np.array([[i, ju]]), np.array([[0.0, 1.0, 3.0]]), np.array([0])),
                      np.empty((0, 4)),
                      step_options(max_bounces=1)["reflect"].nb, refl.nb, off)
    pts, d = refl.points, refl.unfolded
    assert m >= 10
    # seen through the mirror: the lower wall (y = -3); reflected back across y = 3
    assert np.mean(room.score(pts[:m]) > 0.9) > 0.9
    assert np.mean(room.score(d[:m])) < 0.1  # as measured they fit nothing
