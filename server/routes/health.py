"""``GET /health``: liveness for load balancers and the docker healthcheck."""

from __future__ import annotations

from fastapi import APIRouter

from groundgazer import __version__
from server.deps import ManagerDep

router = APIRouter(tags=["health"])


@router.get("/health")
def health(manager: ManagerDep) -> dict:
    """``{"status": "ok", "version": ..., "runs_active": N}``."""
    return {"status": "ok", "version": __version__, "runs_active": len(manager.active_ids())}
