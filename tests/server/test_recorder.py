"""The recorder: one bad row never costs other rows or other runs (issue 10, defect 3).

Before: a pose with t = NaN violated NOT NULL and the recorder dropped its whole batch,
poses of an unrelated run included; t = inf was stored and made the run's history a 500.
"""

from __future__ import annotations

import math

import pytest
from sqlmodel import Session, select

from groundgazer.poses import Pose, PoseStatus
from server import crud
from server.db import create_db_engine, init_db
from server.models import RunEvent
from server.recorder import NOT_STORED, Recorder, storable


def pose(frame: int, t: float | None = None, **fields) -> Pose:
    values = dict(x_m=1.0, y_m=2.0, theta_deg=3.0, status=PoseStatus.MEASURED)
    values.update(fields)
    return Pose(frame, frame * 0.1 if t is None else t, **values)  # type: ignore[arg-type]


@pytest.fixture
def engine(tmp_path):
    engine = create_db_engine(tmp_path / "db.sqlite")
    init_db(engine)
    yield engine
    engine.dispose()


def two_runs(engine) -> tuple[int, int]:
    with Session(engine) as session:
        a = crud.create_run(session, source="a").id
        b = crud.create_run(session, source="b").id
    assert a is not None and b is not None
    return a, b


def stored_frames(engine, run_id: int) -> list[int]:
    with Session(engine) as session:
        rows, _ = crud.query_pose_rows(session, crud.PoseQuery(run_id=run_id))
    return sorted(row[0] for row in rows)


def not_stored_events(engine, run_id: int) -> list[RunEvent]:
    with Session(engine) as session:
        return list(
            session.exec(
                select(RunEvent).where(RunEvent.run_id == run_id, RunEvent.kind == NOT_STORED)
            ).all()
        )


@pytest.mark.parametrize("bad_t", [math.nan, math.inf, -math.inf, 1e300])
def test_a_pose_with_an_unstorable_time_is_refused_alone(engine, bad_t):
    a, b = two_runs(engine)
    recorder = Recorder(engine)
    for k in range(5):
        recorder.add_pose(a, pose(k))
        recorder.add_pose(b, pose(k, t=bad_t if k == 2 else None))
    recorder.flush()
    assert stored_frames(engine, a) == [0, 1, 2, 3, 4]
    assert stored_frames(engine, b) == [0, 1, 3, 4]
    events = not_stored_events(engine, b)
    assert [e.frame for e in events] == [2]
    assert "finite" in events[0].message or "outside" in events[0].message
    assert recorder.not_stored == {b: 1}
    assert not_stored_events(engine, a) == []


def test_a_failing_batch_is_written_again_row_by_row(engine):
    """A row the checks before queuing cannot see (here a frame stored twice: the primary key)
    fails the batch's transaction; every other row of the batch still lands."""
    a, b = two_runs(engine)
    recorder = Recorder(engine)
    recorder.add_pose(b, pose(7))
    recorder.flush()
    for k in range(10):
        recorder.add_pose(a, pose(k))
    recorder.add_pose(b, pose(7))  # again: refused by the primary key
    recorder.add_pose(b, pose(8))
    recorder.add_event(a, "note", "still here")
    recorder.update_run(a, frames=10)
    written = recorder.flush()
    assert written == 10 + 1 + 1  # a's poses, b's frame 8, the event
    assert stored_frames(engine, a) == list(range(10))
    assert stored_frames(engine, b) == [7, 8]
    events = not_stored_events(engine, b)
    assert [e.frame for e in events] == [7] and "IntegrityError" in events[0].message
    with Session(engine) as session:
        run_a = crud.get_run(session, run_id=a)
        assert run_a is not None and run_a.frames == 10
        assert [e.kind for e in crud.list_events(session, run_id=a)[0]] == ["note"]
    assert recorder.failed_flushes == 1


def test_non_finite_optional_values_are_stored_as_missing():
    cleaned = storable(pose(3, x_m=math.inf, sigma_x_mm=math.nan, square=(1, 2)))
    assert (cleaned.x_m, cleaned.y_m, cleaned.theta_deg, cleaned.square) == (None, None, None, None)
    assert cleaned.sigma_x_mm is None and cleaned.t == pose(3).t
    sigma_only = storable(pose(3, sigma_y_mm=math.inf))
    assert sigma_only.sigma_y_mm is None and sigma_only.x_m == 1.0
    assert storable(pose(3)) == pose(3)
