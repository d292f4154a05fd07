"""The localizer's stage seam: every stage implements ScanStage; a mirror stage that fails to
import is a StageError, not a silent fall-back to no preprocessing."""

from __future__ import annotations

import sys

import pytest

from mcl.config import Config
from mcl.errors import StageError
from mcl.jobs.localize import make_stage
from mcl.preprocess import NoPreprocessing, ScanStage


def test_a_failed_mirror_import_is_a_stage_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "mirror_pre", None)  # import mirror_pre -> ImportError
    with pytest.raises(StageError, match="mirror_pre cannot be imported"):
        make_stage(Config(), True)
    assert isinstance(make_stage(Config(), False), NoPreprocessing)  # not asked for: fine


def test_the_mirror_stage_implements_the_protocol_in_full():
    stage = make_stage(Config(), True)
    assert isinstance(stage, ScanStage)
    assert stage.name == "mirror"
    assert isinstance(stage.summary(), dict)
    stage.reset()


def test_the_localizer_refuses_an_incomplete_stage(demo_map):
    from mcl.localizer import Localizer

    class HalfStage:
        name = "half"

        def process(self, ranges, bearings, laser_xy, pose, covariance, score, stamp):
            return ranges, {}

    with pytest.raises(StageError, match="lacks reset, summary"):
        Localizer(demo_map, Config(), preprocessor=HalfStage())
