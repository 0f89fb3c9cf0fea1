"""Anchoring revises the stored poses of one relative segment, never those of another."""

from __future__ import annotations

import pytest
from sqlmodel import Session

from groundgazer.floor import default_floor
from groundgazer.geometry import SE2
from groundgazer.poses import Pose, PoseReason, PoseStatus
from server import crud
from server.db import create_db_engine, init_db
from server.settings import Settings

pytestmark = pytest.mark.usefixtures("database")  # SQLite and PostgreSQL: tests/server/conftest.py


def test_anchoring_a_segment_revises_its_poses_only(tmp_path):
    engine = create_db_engine(Settings(data_dir=tmp_path).db_url)
    init_db(engine)
    floor = default_floor()
    with Session(engine) as session:
        run_id = crud.create_run(session, source="sim", name="segments").id
        # frames 0-4: a segment never anchored; 5-9: a segment a marker anchors at frame 10
        poses = [
            Pose(k, k * 0.1, 0.01 * k, 0.0, 0.0, PoseStatus.TRACKED, False, None, 0.05, 0.04, 0.01)
            for k in range(10)
        ]
        poses[5] = Pose(5, 0.5, 0.0, 0.0, 0.0, PoseStatus.TRACKED, False, None, 0.05, 0.04, 0.01,
                        PoseReason.AMBIGUOUS)  # fmt: skip
        crud.insert_poses(session, run_id=run_id, poses=poses)
        turn = SE2((1.0, 2.0), 90.0)
        changed = crud.revise_unanchored_poses(
            session, run_id=run_id, T_world_start=turn, before_frame=10, from_frame=5, floor=floor
        )
        assert changed == 5
        stored = {p.frame: p for p in crud.iter_poses(session, crud.PoseQuery(run_id=run_id))}
    for k in range(5):
        assert not stored[k].anchored and stored[k].x_m == poses[k].x_m
    for k in range(5, 10):
        p = stored[k]
        assert p.anchored and p.square is not None
        assert abs(p.x_m - 1.0) < 1e-12 and abs(p.y_m - (2.0 + poses[k].x_m)) < 1e-12
        # a quarter turn swaps the axes' sigmas; the reason stays
        assert (p.sigma_x_mm, p.sigma_y_mm) == (0.04, 0.05)
    assert stored[5].reason == PoseReason.AMBIGUOUS
    engine.dispose()
