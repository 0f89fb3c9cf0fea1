"""Scoring a run against its labels: the paper's table, per-frame errors, figures.

Labels play the role of truth: the active labels of a frame are averaged
into ONE truth pose (``labeler.consensus_poses``: mean position, circular-mean
heading), so every labelled frame weighs the same; the annotators' agreement
is reported beside the table.  The estimates are the run's stored poses of
those frames.  The math is the library's (``groundgazer.metrics``,
``groundgazer.plots``); ``docs/labeling.md`` documents the JSON.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from fastapi import APIRouter, HTTPException, Response, status
from fastapi.responses import StreamingResponse
from sqlmodel import Session, col, select

from groundgazer import plots
from groundgazer.metrics import (
    PAPER_TABLE_I,
    STAT_NAMES,
    FrameErrors,
    compute_errors,
    errors_csv_lines,
    table_from_errors,
)
from groundgazer.poses import Pose
from labeler import agreement, consensus_poses
from server import crud
from server.deps import ManagerDep, SessionDep
from server.label_models import active_marks, label_records, unlabelable_counts
from server.models import PoseRow
from server.routes.runs import get_run_or_404

router = APIRouter(prefix="/api", tags=["scores"])

WORST_COUNT = 10


@dataclass(frozen=True)
class RunScore:
    errors: FrameErrors
    n_labels: int
    records: list


def score_run(session: Session, manager, run_id: int) -> RunScore:
    """Errors of the run's estimates against its consensus labels (frames in order)."""
    records = label_records(session, run_id=run_id)
    loaded = manager.rig_and_floor(run_id)
    floor = None if loaded is None else loaded[1]
    truth = consensus_poses(records, floor=floor)
    frames = [pose.frame for pose in truth]
    estimates: list[Pose] = []
    for start in range(0, len(frames), 500):  # SQLite's bound-parameter limit
        chunk = frames[start : start + 500]
        rows = session.exec(
            select(PoseRow).where(PoseRow.run_id == run_id, col(PoseRow.frame).in_(chunk))
        ).all()
        estimates.extend(crud.pose_from_row(row) for row in rows)
    return RunScore(compute_errors(truth, estimates, floor=floor), len(records), records)


def _frames_json(errors: FrameErrors) -> list[dict]:
    def num(value: float, scale: float = 1.0) -> float | None:
        return None if not np.isfinite(value) else round(float(value) * scale, 4)

    return [
        {
            "frame": int(errors.frame[i]),
            "t": float(errors.t[i]),
            "e_x_mm": num(errors.e_x_m[i], 1000.0),
            "e_y_mm": num(errors.e_y_m[i], 1000.0),
            "e_theta_deg": num(errors.e_theta_deg[i]),
            "e_pos_mm": num(errors.position_error_m[i], 1000.0),
            "wrong_square": bool(errors.wrong_square[i]),
            "status": errors.status[i],
        }
        for i in range(len(errors.frame))
    ]


@router.get("/runs/{run_id}/score")
def run_score(run_id: int, session: SessionDep, manager: ManagerDep):
    """The paper's error table for the run's estimates against its labels, with agreement and worst frames."""
    get_run_or_404(session, run_id)
    score = score_run(session, manager, run_id)
    worst = score.errors.worst(WORST_COUNT)
    for row in worst:
        for key in ("e_x_mm", "e_y_mm", "e_theta_deg"):
            row[key] = round(row[key], 4)
        row["label_url"] = f"/label?run={run_id}&frame={row['frame']}"
    base = f"/api/runs/{run_id}"
    has_labels = len(score.errors.frame) > 0
    return {
        "run_id": run_id,
        "truth": "labels",
        "truth_rule": "mean of the active labels of each frame (circular mean for heading)",
        "n_labels": score.n_labels,
        "n_labeled_frames": int(len(score.errors.frame)),
        "table": table_from_errors(score.errors).to_json(),
        "paper": {
            name: dict(zip(STAT_NAMES, values, strict=True))
            for name, values in PAPER_TABLE_I.items()
        },
        "agreement": agreement(score.records).to_json(worst=WORST_COUNT),
        # kept frames someone marked as impossible to label (laser invisible, blurred, ...)
        "unlabelable": unlabelable_counts(active_marks(session, run_id=run_id)),
        "worst": worst,
        "frames": _frames_json(score.errors),
        "links": {
            "cdf_png": f"{base}/score/cdf.png" if has_labels else None,
            "errors_png": f"{base}/score/errors.png" if has_labels else None,
            "errors_csv": f"{base}/errors.csv",
            "labels_csv": f"{base}/labels.csv",
            "score_page": f"/score?run={run_id}",
        },
    }


def _figure(session: Session, manager, run_id: int, draw) -> Response:
    get_run_or_404(session, run_id)
    score = score_run(session, manager, run_id)
    if not np.any(score.errors.has_pose):
        raise HTTPException(
            status.HTTP_404_NOT_FOUND,
            detail=f"run {run_id} has no labelled frame with an estimate yet",
        )
    return Response(
        content=draw(score.errors), media_type="image/png", headers={"Cache-Control": "no-store"}
    )


@router.get("/runs/{run_id}/score/cdf.png")
def run_score_cdf(run_id: int, session: SessionDep, manager: ManagerDep):
    """CDFs of the absolute errors (the paper's Fig. 6b) against the labels."""
    return _figure(session, manager, run_id, plots.cdf_png_bytes)


@router.get("/runs/{run_id}/score/errors.png")
def run_score_errors(run_id: int, session: SessionDep, manager: ManagerDep):
    """Errors over time (the paper's Fig. 6a) against the labels."""
    return _figure(session, manager, run_id, plots.errors_png_bytes)


@router.get("/runs/{run_id}/errors.csv")
def run_errors_csv(run_id: int, session: SessionDep, manager: ManagerDep):
    """Per-frame errors against the labels: frame,t,e_x_mm,e_y_mm,e_theta_deg,wrong_square,status."""
    get_run_or_404(session, run_id)
    score = score_run(session, manager, run_id)
    return StreamingResponse(
        iter(errors_csv_lines(score.errors)),
        media_type="text/csv",
        headers={"Content-Disposition": f'attachment; filename="run{run_id}-errors.csv"'},
    )
