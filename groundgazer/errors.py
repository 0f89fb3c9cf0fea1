"""One exception base with a subclass per domain.

"Nothing detected" is a result (a status on the frame), never an exception;
these are for inputs a user has to fix.
"""

from __future__ import annotations


class GroundGazerError(Exception):
    """Base of every error GroundGazer raises on purpose; its message is one line for the user."""


class FloorMapError(GroundGazerError):
    """A floor.yaml that is missing, malformed or inconsistent."""


class RigError(GroundGazerError):
    """A rig.yaml that is missing, malformed or lacks a needed section."""


class CalibrationError(GroundGazerError):
    """A calibration that cannot be computed from the given images or points."""


class SourceError(GroundGazerError):
    """A frame source (folder, video, camera) that cannot be opened."""


class SourceGone(SourceError):
    """A source that disappeared while it was read (folder removed, files deleted, video cut
    short): the run ends ``failed`` with this reason, not ``finished``."""


class ImageTooLarge(SourceError):
    """An image whose header declares more pixels than allowed (refused before decoding)."""


class PoseFileError(GroundGazerError):
    """A pose or ground-truth CSV that cannot be read."""
