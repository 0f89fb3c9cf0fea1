"""``read_ahead``: frames from a reader thread, in order, errors after the frames before them."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from groundgazer.readahead import read_ahead
from groundgazer.sources import SourceFrame


def frames(count: int, *, fail_at: int | None = None, closed: list[bool] | None = None):
    try:
        for k in range(count):
            if k == fail_at:
                raise OSError(f"frame {k}: gone")
            yield SourceFrame(k, k / 10, np.full((2, 2, 3), k % 255, dtype=np.uint8))
    finally:
        if closed is not None:
            closed.append(True)


@pytest.mark.parametrize("depth", [1, 3, 50])
def test_frames_come_out_in_order_and_complete(depth: int) -> None:
    out = list(read_ahead(frames(40), depth=depth))
    assert [f.index for f in out] == list(range(40))
    assert all(int(f.image[0, 0, 0]) == f.index for f in out if f.image is not None)


def test_a_source_error_comes_after_the_frames_before_it() -> None:
    seen = []
    with pytest.raises(OSError, match="frame 5: gone"):
        for frame in read_ahead(frames(10, fail_at=5), depth=2):
            seen.append(frame.index)
    assert seen == [0, 1, 2, 3, 4]


def test_stopping_early_ends_the_reader_and_closes_the_source() -> None:
    closed: list[bool] = []
    before = threading.active_count()
    ahead = read_ahead(frames(10**6, closed=closed), depth=2)
    assert next(ahead).index == 0
    ahead.close()
    assert closed == [True]
    assert threading.active_count() == before


def test_depth_below_one_is_refused() -> None:
    with pytest.raises(ValueError, match="at least 1"):
        next(read_ahead(frames(1), depth=0))
