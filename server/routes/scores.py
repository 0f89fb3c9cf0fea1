"""Scoring a run against its labels: the paper's table, per-frame errors, figures.

Labels play the role of truth: the active labels of a frame are averaged
into ONE truth pose (``labeler.consensus_poses``: mean position, circular-mean
heading), so every labelled frame weighs the same; the annotators' agreement
is reported beside the table.  The estimates are the run's stored poses of
those frames.  The math is the library's (``groundgazer.metrics``,
``groundgazer.plots``); ``docs/labeling.md`` documents the JSON.
"""

from __future__ import annotations

import hashlib
import threading
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
from fastapi import APIRouter, HTTPException, Request, Response, status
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
from server.errors import file_responses
from server.label_models import active_marks, label_records, unlabelable_counts
from server.models import PoseRow
from server.params import RunId
from server.routes.runs import get_run_or_404

router = APIRouter(prefix="/api", tags=["scores"])

WORST_COUNT = 10
FIGURE_CACHE_SIZE = 32  # PNGs of ~60 kB


def errors_version(errors: FrameErrors) -> str:
    """A short hash of what the figures show (every frame's errors): a new, edited or deleted
    label, or a revised estimate, changes it; nothing else does."""
    digest = hashlib.sha1()
    for array in (errors.frame, errors.t, errors.e_x_m, errors.e_y_m, errors.e_theta_deg):
        digest.update(np.ascontiguousarray(array, dtype=np.float64).tobytes())
    digest.update(np.asarray(errors.wrong_square, dtype=bool).tobytes())
    digest.update("|".join(errors.status).encode())
    return digest.hexdigest()[:16]


class FigureCache:
    """Drawn figures by (run, figure, errors version), least recently used dropped: matplotlib
    takes seconds on a busy machine, and the score page asks for the figures every refresh."""

    def __init__(self, size: int = FIGURE_CACHE_SIZE) -> None:
        self.size = size
        self._png: OrderedDict[tuple[int, str, str], bytes] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, key: tuple[int, str, str], draw) -> bytes:
        with self._lock:
            if key in self._png:
                self._png.move_to_end(key)
                return self._png[key]
        png = draw()  # outside the lock: two figures may be drawn at once
        with self._lock:
            self._png[key] = png
            while len(self._png) > self.size:
                self._png.popitem(last=False)
        return png


def figure_cache(request: Request) -> FigureCache:
    state = request.app.state
    if getattr(state, "figure_cache", None) is None:
        state.figure_cache = FigureCache()
    return state.figure_cache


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
def run_score(run_id: RunId, session: SessionDep, manager: ManagerDep):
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
    version = errors_version(score.errors)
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
        "figures_version": version,
        "agreement": agreement(score.records).to_json(worst=WORST_COUNT),
        # kept frames someone marked as impossible to label (laser invisible, blurred, ...)
        "unlabelable": unlabelable_counts(active_marks(session, run_id=run_id)),
        "worst": worst,
        "frames": _frames_json(score.errors),
        "links": {
            # ?v= the figures' version: a new URL exactly when they change, so browsers may cache them
            "cdf_png": f"{base}/score/cdf.png?v={version}" if has_labels else None,
            "errors_png": f"{base}/score/errors.png?v={version}" if has_labels else None,
            "errors_csv": f"{base}/errors.csv",
            "labels_csv": f"{base}/labels.csv",
            "score_page": f"/score?run={run_id}",
        },
    }


def _figure(
    request: Request, session: Session, manager, run_id: int, name: str, draw, v: str | None
) -> Response:
    get_run_or_404(session, run_id)
    score = score_run(session, manager, run_id)
    if not np.any(score.errors.has_pose):
        raise HTTPException(
            status.HTTP_404_NOT_FOUND,
            detail=f"run {run_id} has no labelled frame with an estimate yet",
        )
    version = errors_version(score.errors)
    png = figure_cache(request).get((run_id, name, version), lambda: draw(score.errors))
    # the URL with the current ?v= never changes its content; without it, always revalidate
    cache = "public, max-age=31536000, immutable" if v == version else "no-cache"
    return Response(
        content=png,
        media_type="image/png",
        headers={"Cache-Control": cache, "ETag": f'"{version}"', "X-Figures-Version": version},
    )


@router.get(
    "/runs/{run_id}/score/cdf.png", response_class=Response, responses=file_responses("image/png")
)
def run_score_cdf(
    run_id: RunId, request: Request, session: SessionDep, manager: ManagerDep, v: str | None = None
):
    """CDFs of the absolute errors (the paper's Fig. 6b) against the labels (drawn once per
    version of the errors; ``v`` = the score's ``figures_version``)."""
    return _figure(request, session, manager, run_id, "cdf", plots.cdf_png_bytes, v)


@router.get(
    "/runs/{run_id}/score/errors.png",
    response_class=Response,
    responses=file_responses("image/png"),
)
def run_score_errors(
    run_id: RunId, request: Request, session: SessionDep, manager: ManagerDep, v: str | None = None
):
    """Errors over time (the paper's Fig. 6a) against the labels (cached like cdf.png)."""
    return _figure(request, session, manager, run_id, "errors", plots.errors_png_bytes, v)


@router.get(
    "/runs/{run_id}/errors.csv", response_class=Response, responses=file_responses("text/csv")
)
def run_errors_csv(run_id: RunId, session: SessionDep, manager: ManagerDep):
    """Per-frame errors against the labels: frame,t,e_x_mm,e_y_mm,e_theta_deg,wrong_square,status."""
    get_run_or_404(session, run_id)
    score = score_run(session, manager, run_id)
    return StreamingResponse(
        iter(errors_csv_lines(score.errors)),
        media_type="text/csv",
        headers={"Content-Disposition": f'attachment; filename="run{run_id}-errors.csv"'},
    )
