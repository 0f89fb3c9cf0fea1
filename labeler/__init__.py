"""The labelling domain in plain Python (no HTTP): clicked points -> pose label, label checks,
which frames to offer, and agreement between annotators.

    from labeler import label_pose
    label = label_pose(crosshair_px, corners_px, rig=rig, floor=floor, estimate=pose)
"""

from __future__ import annotations

from labeler.agreement import FrameAgreement, RunAgreement, agreement
from labeler.geometry import LabelPose, LabelRejected, LabelTolerances
from labeler.label import click_uncertainty, label_jacobian, label_pose
from labeler.offering import FrameOffer, next_frame
from labeler.records import LabelRecord, consensus_poses

__all__ = [
    "FrameAgreement",
    "FrameOffer",
    "LabelPose",
    "LabelRecord",
    "LabelRejected",
    "LabelTolerances",
    "RunAgreement",
    "agreement",
    "click_uncertainty",
    "consensus_poses",
    "label_jacobian",
    "label_pose",
    "next_frame",
]
