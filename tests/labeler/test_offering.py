from __future__ import annotations

import pytest

from groundgazer.poses import Pose, PoseStatus
from labeler import LabelRecord, next_frame
from labeler.offering import spread_order

KEPT = [(10 * k, k * 1.2) for k in range(9)]  # frames 0, 10, ..., 80


def rec(frame: int, who: str, x: float = 1.0, y: float = 1.0, theta: float = 0.0) -> LabelRecord:
    return LabelRecord(frame=frame, annotator=who, x_m=x, y_m=y, theta_deg=theta)


def test_first_offers_spread_over_the_whole_run():
    order = spread_order(9, [])
    assert order[:3] == [4, 1, 6]  # the middle first, then the middle of each half
    assert sorted(order) == list(range(9))
    assert spread_order(9, [0, 8])[:3] == [4, 2, 6]  # labelled frames count like the run's ends


def test_a_session_labels_unlabeled_frames_first_spread_out_then_disagreements():
    records: list[LabelRecord] = []
    seen = []
    for _ in range(len(KEPT)):
        offer = next_frame(KEPT, records, annotator="ana")
        assert offer.reason == "unlabeled"
        seen.append(offer.frame)
        records.append(rec(offer.frame, "ana"))
    assert seen[0] == 40
    assert sorted(seen) == [f for f, _ in KEPT]
    done = next_frame(KEPT, records, annotator="ana")
    assert done.frame is None and done.reason == "done"
    assert done.counts.labeled_by_annotator == 9 and done.counts.remaining == 0


def test_a_second_annotator_gets_the_frames_with_the_largest_disagreement_first():
    records = [rec(f, "ana") for f, _ in KEPT]
    records.append(rec(30, "ben", x=1.004))  # ben disagrees by 4 mm on frame 30
    estimates = {
        50: Pose(50, 6.0, 1.0, 1.0, 3.0, PoseStatus.MEASURED)
    }  # estimate 3 deg off on frame 50
    offer = next_frame(KEPT, records, annotator="cleo", estimates=estimates)
    assert offer.reason == "disagreement"
    assert offer.frame == 50  # 3 deg x 2.5 mm/deg = 7.5 mm beats 4 mm
    assert offer.disagreement_mm == pytest.approx(7.5)
    offer = next_frame(KEPT, records, annotator="cleo", estimates=estimates, skip=[50])
    assert offer.frame == 30
    assert offer.disagreement_mm == pytest.approx(4.0)
    # ben already labelled frame 30 himself: he is not offered it again
    assert next_frame(KEPT, records, annotator="ben", estimates=estimates).frame == 50


def test_skipped_frames_are_not_offered_again_and_are_counted():
    offer = next_frame(KEPT, [], annotator="ana", skip=[40])
    assert offer.frame != 40
    assert offer.counts.skipped == 1 and offer.counts.remaining == 8
    everything = next_frame(KEPT, [], annotator="ana", skip=[f for f, _ in KEPT])
    assert everything.frame is None


def test_offer_json_has_frame_time_and_counts():
    data = next_frame(KEPT, [rec(40, "ben")], annotator="ana").to_json()
    assert data["frame"] in (10, 20, 60)
    assert data["t"] == pytest.approx(data["frame"] / 10 * 1.2)
    assert data["counts"] == {
        "kept": 9,
        "labeled": 1,
        "labeled_by_annotator": 0,
        "skipped": 0,
        "remaining": 9,
        "unlabelable": 0,
    }


def test_frames_marked_unlabelable_are_offered_to_nobody_and_counted():
    marked = [40, 20]
    for annotator, records in (("ana", []), ("ben", [rec(30, "ana")])):
        seen = []
        skip: list[int] = []
        while (
            offer := next_frame(KEPT, records, annotator=annotator, skip=skip, unlabelable=marked)
        ).frame is not None:
            seen.append(offer.frame)
            skip.append(offer.frame)
        assert seen and not set(seen) & set(marked)
        assert offer.counts.unlabelable == 2
    # a marked frame someone labelled earlier is not offered for a second opinion either
    records = [rec(40, "ana"), rec(40, "ben", x=1.01)]
    offer = next_frame(
        KEPT, records, annotator="cleo", skip=[f for f, _ in KEPT if f != 40], unlabelable=[40]
    )
    assert offer.frame is None and offer.counts.remaining == 0
