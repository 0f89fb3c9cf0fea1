from __future__ import annotations

import math

import pytest

from groundgazer.floor import default_floor
from labeler import LabelRecord, agreement, consensus_poses


def rec(frame: int, who: str, x_mm: float, y_mm: float, theta: float) -> LabelRecord:
    return LabelRecord(
        frame=frame,
        annotator=who,
        x_m=x_mm / 1000,
        y_m=y_mm / 1000,
        theta_deg=theta,
        t=frame * 0.12,
    )


def test_pairwise_differences_are_the_labels_own_uncertainty():
    records = [
        rec(0, "ana", 1000.0, 2000.0, 10.0),
        rec(0, "ben", 1001.0, 2000.0, 10.5),  # 1 mm, 0.5 deg apart
        rec(1, "ana", 1500.0, 2500.0, 20.0),
        rec(1, "ben", 1500.0, 2503.0, 20.0),  # 3 mm apart in y
        rec(2, "ana", 1700.0, 2700.0, 30.0),  # one annotator only: not a pair
    ]
    result = agreement(records)
    assert result.n_labeled_frames == 3
    assert result.n_multi_frames == 2
    assert result.n_pairs == 2
    assert result.x_mm.mean == pytest.approx(0.5)
    assert result.y_mm.max == pytest.approx(3.0)
    assert result.distance_mm.mean == pytest.approx(2.0)
    assert result.theta_deg.max == pytest.approx(0.5)
    assert result.annotators == ("ana", "ben")
    worst_first = result.to_json()["frames"]
    assert [f["frame"] for f in worst_first] == [1, 0]
    assert worst_first[0]["spread_y_mm"] == pytest.approx(3.0)


def test_headings_across_180_degrees_agree_closely_and_average_without_flipping():
    records = [
        rec(5, "ana", 1000, 1000, 179.8),
        rec(5, "ben", 1000, 1000, -179.8),
        rec(5, "cleo", 1000, 1000, 180.0),
    ]
    result = agreement(records)
    assert result.frames[0].spread_theta_deg == pytest.approx(0.4)
    assert result.theta_deg.max == pytest.approx(0.4)
    (truth,) = consensus_poses(records, floor=default_floor())
    assert abs(abs(truth.theta_deg) - 180.0) < 1e-9


def test_consensus_is_one_truth_pose_per_frame_at_the_annotators_mean():
    records = [
        rec(3, "ana", 1000, 2000, 10),
        rec(3, "ben", 1002, 2004, 12),
        rec(7, "ana", 1200, 2100, -5),
    ]
    truth = consensus_poses(records, floor=default_floor())
    assert [p.frame for p in truth] == [3, 7]
    assert truth[0].x_m == pytest.approx(1.001)
    assert truth[0].y_m == pytest.approx(2.002)
    assert truth[0].theta_deg == pytest.approx(11.0)
    assert truth[0].square == (6, 12)
    assert truth[1].t == pytest.approx(7 * 0.12)


def test_no_pairs_gives_empty_statistics_not_zero():
    result = agreement([rec(0, "ana", 1, 1, 0)])
    assert result.n_pairs == 0
    assert math.isnan(result.distance_mm.mean)
    assert result.to_json()["pairwise"]["distance_mm"]["mean"] is None
