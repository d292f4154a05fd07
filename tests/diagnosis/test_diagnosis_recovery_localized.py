"""The diagnosis without --poses (the recording localized first, split from
test_diagnosis_recovery.py so that the two run side by side, ``--dist loadfile``): a latency
the localizer absorbs is recovered by timing its poses against the odometry; the control
yields no finding."""

from __future__ import annotations


def findings(doc: dict) -> dict:
    return {f["effect"]: f for f in doc["findings"]}


def test_latency_found_when_localizing_itself(localized_case):
    """Without --poses the localizer follows the scans and absorbs the latency; timing its
    poses against the odometry recovers it, and re-localizing with it converges."""
    doc = localized_case("latency25")["doc"]
    f = findings(doc)
    assert "latency" in f
    assert abs(f["latency"]["parameters"]["delay_s"] - 0.025) < 0.005
    assert "mount_offset" not in f and "range_bias" not in f
    assert 2 <= len(doc["rounds"]) <= 3
    assert abs(doc["rounds"][0]["localization_lag_s"] - 0.025) < 0.01


def test_control_localizing_itself_has_no_finding(localized_case):
    doc = localized_case("control")["doc"]
    assert doc["findings"] == []
    assert len(doc["rounds"]) == 1
    assert abs(doc["rounds"][0]["localization_lag_s"]) < 0.008
