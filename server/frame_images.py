"""Decoded kept frames, least recently used dropped: the labeler refines several clicks per frame.

A 1920x1200 JPEG takes 4-15 ms to decode; a labelling session asks for the same
frame once per click and once per submit.  Keys include the file's size and
modification time, so a rewritten file is read again.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from pathlib import Path

import cv2
import numpy as np

FRAME_CACHE_SIZE = 4  # decoded 1920x1200 BGR frames are ~7 MB each


class FrameImageCache:
    def __init__(self, size: int = FRAME_CACHE_SIZE) -> None:
        self.size = size
        self._images: OrderedDict[tuple, np.ndarray] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, path: Path) -> np.ndarray | None:
        """The BGR image at ``path``, or None when it is missing or does not decode."""
        try:
            stat = path.stat()
        except OSError:
            return None
        key = (str(path), stat.st_size, stat.st_mtime_ns)
        with self._lock:
            if key in self._images:
                self._images.move_to_end(key)
                return self._images[key]
        image = cv2.imdecode(np.fromfile(path, dtype=np.uint8), cv2.IMREAD_COLOR)
        if image is None:
            return None
        image.setflags(write=False)  # shared between requests
        with self._lock:
            self._images[key] = image
            while len(self._images) > self.size:
                self._images.popitem(last=False)
        return image
