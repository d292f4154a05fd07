"""The ScanStage protocol (mcl.preprocess): the null stage and the mirror stage implement it in
full; an object that does not is a StageError naming what it lacks."""

from __future__ import annotations

import numpy as np
import pytest

from mcl.errors import StageError
from mcl.preprocess import MEMBERS, NoPreprocessing, ScanStage, require_stage


def test_null_stage_implements_the_protocol_and_passes_the_scan_through():
    stage = NoPreprocessing()
    assert isinstance(stage, ScanStage)
    assert require_stage(stage) is stage
    ranges = np.array([1.0, np.inf, np.nan, 2.5])
    out, report = stage.process(ranges, np.linspace(-1, 1, 4), np.zeros(2), np.zeros(3),
                                np.eye(3), lambda p: np.zeros(len(p)), 0.0)
    assert out is ranges and report == {}
    assert stage.summary() == {} and stage.reset() is None and stage.name == "none"


def test_mirror_stage_implements_the_protocol():
    mirror_pre = pytest.importorskip("mirror_pre")
    stage = mirror_pre.make_stage({})
    assert isinstance(stage, ScanStage)
    assert require_stage(stage) is stage
    assert isinstance(stage.summary(), dict)


class _OnlyProcess:
    name = "half"

    def process(self, ranges, bearings, laser_xy, pose, covariance, score, stamp):
        return ranges, {}


class _NameNotString(NoPreprocessing):
    name = 3


class _ResetNotCallable(NoPreprocessing):
    reset = None


@pytest.mark.parametrize("obj, words", [
    (_OnlyProcess(), ["_OnlyProcess", "lacks reset, summary"]),
    (object(), ["object", "lacks " + ", ".join(MEMBERS)]),
    (_NameNotString(), ["name is not a string"]),
    (_ResetNotCallable(), ["reset not callable"]),
])
def test_an_incomplete_stage_is_a_stage_error_naming_what_it_lacks(obj, words):
    assert not isinstance(obj, ScanStage) or not isinstance(getattr(obj, "name", ""), str) \
        or not callable(getattr(obj, "reset", None))
    with pytest.raises(StageError) as e:
        require_stage(obj)
    for w in words:
        assert w in str(e.value)
