"""JPEG frames decoded whole, or only in a pixel box with libjpeg-turbo's lossless crop.

``decode_jpeg_region`` is what a source hands ``Localizer.process`` for the box
``Localizer.wanted_region()`` names.  Measured on the simulator's ``paper`` frames at
quality 90 (350 kB, 1920x1200, 4:2:0; docs/benchmarks.md, "Decoding only what is read"),
callgrind instructions per decode, CPU medians at load 10-11 on 2 cores in brackets:

- ``cv2.imdecode`` of the whole frame: 58 M (12.0 ms); PyTurboJPEG's whole decode on
  Debian's libturbojpeg 2.1.5: 60 M (10.8 ms), the same pixels.  Whole frames are
  therefore decoded by OpenCV (``decode_jpeg``): TurboJPEG is no faster and OpenCV is what
  every other path uses.
- A region: Debian 12 ships the TurboJPEG 2 API, which has no partial decode
  (``tj3SetCroppingRegion`` is TurboJPEG 3, libjpeg-turbo >= 3.0, which PyTurboJPEG 2.x
  requires and refuses to load without).  PyTurboJPEG 1.8 offers the lossless crop
  (``tjTransform`` with ``TJXOPT_CROP``): it entropy-decodes the whole scan, re-encodes the
  box, and the box is then decoded.  The localizer's box is 60 % of the frame (the lattice
  window spans most of a fisheye frame): 98 M (18.1 ms), more than the whole decode; a crop
  of one MCU, i.e. the entropy pass alone, is 38 M (6.9 ms).  ``decode_jpeg_region``
  therefore crops only boxes below ``CROP_PAYS_FRACTION`` of the frame and decodes larger
  ones whole; with this localizer's boxes that is every frame.
- simplejpeg bundles a recent libjpeg-turbo but offers only whole, scaled and grey decodes;
  a scaled or grey decode changes the pixels the localizer reads, and so its poses.

The bound of any decode of these frames is the entropy (Huffman) decoding of the scan,
about two thirds of a whole decode: a crop or a TurboJPEG 3 partial decode still
entropy-decodes every row above and inside the box (a frame without restart markers cannot
be entered in the middle; with one per MCU row the crop is no faster either).

Cropped pixels are bit-identical to a whole decode: the crop is widened by one MCU on each
side that is not the frame's edge, because libjpeg's fancy chroma upsampling reads the
neighbouring chroma samples, which a crop edge replaces by its own.  Without PyTurboJPEG or
its library every box is decoded whole, so nothing breaks.
"""

from __future__ import annotations

import logging
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache
from typing import Any

import cv2
import numpy as np

log = logging.getLogger(__name__)

JPEG_MAGIC = b"\xff\xd8"


@dataclass(frozen=True)
class PixelBox:
    """A box of whole pixels, half-open: columns ``x0 <= u < x1``, rows ``y0 <= v < y1``."""

    x0: int
    y0: int
    x1: int
    y1: int

    def __post_init__(self) -> None:
        if not (self.x0 <= self.x1 and self.y0 <= self.y1):
            raise ValueError(f"PixelBox: expected x0 <= x1 and y0 <= y1, got {self}")

    @classmethod
    def whole(cls, size: tuple[int, int]) -> PixelBox:
        """The whole ``(width, height)`` frame."""
        return cls(0, 0, int(size[0]), int(size[1]))

    @classmethod
    def covering(
        cls, points_px: np.ndarray, *, margin: int, size: tuple[int, int]
    ) -> PixelBox | None:
        """The box holding every finite ``(N,2)`` point (u, v) with ``margin`` px around it,
        clipped to the ``(width, height)`` frame; None when no point is finite."""
        pts = np.asarray(points_px, dtype=np.float64).reshape(-1, 2)
        pts = pts[np.isfinite(pts).all(axis=1)]
        if not len(pts):
            return None
        lo = np.floor(pts.min(axis=0)).astype(int) - margin
        hi = np.floor(pts.max(axis=0)).astype(int) + 1 + margin
        return cls(int(lo[0]), int(lo[1]), int(hi[0]), int(hi[1])).clipped(size)

    @property
    def width(self) -> int:
        return self.x1 - self.x0

    @property
    def height(self) -> int:
        return self.y1 - self.y0

    @property
    def slices(self) -> tuple[slice, slice]:
        """``image[box.slices]`` is the box's pixels."""
        return slice(self.y0, self.y1), slice(self.x0, self.x1)

    def contains(self, other: PixelBox) -> bool:
        return (
            self.x0 <= other.x0
            and self.y0 <= other.y0
            and other.x1 <= self.x1
            and other.y1 <= self.y1
        )

    def union(self, other: PixelBox) -> PixelBox:
        return PixelBox(
            min(self.x0, other.x0),
            min(self.y0, other.y0),
            max(self.x1, other.x1),
            max(self.y1, other.y1),
        )

    def clipped(self, size: tuple[int, int]) -> PixelBox:
        w, h = int(size[0]), int(size[1])
        x0, y0 = min(max(self.x0, 0), w), min(max(self.y0, 0), h)
        return PixelBox(x0, y0, max(x0, min(self.x1, w)), max(y0, min(self.y1, h)))


@dataclass(frozen=True)
class DecodedRegion:
    """The pixels of one frame inside ``box`` only.

    ``image`` ``(box.height, box.width, 3)`` BGR uint8 is the frame's ``image[box.slices]``;
    ``frame_size`` is the whole frame's (width, height); ``full()`` decodes the whole frame
    (None when it cannot), for a stage that needs pixels outside the box.
    """

    image: np.ndarray
    box: PixelBox
    frame_size: tuple[int, int]
    full: Callable[[], np.ndarray | None]

    def __post_init__(self) -> None:
        if self.image.shape[:2] != (self.box.height, self.box.width):
            raise ValueError(
                f"DecodedRegion: image {self.image.shape[:2]} does not match box "
                f"{(self.box.height, self.box.width)}"
            )
        if not PixelBox.whole(self.frame_size).contains(self.box):
            raise ValueError(f"DecodedRegion: box {self.box} outside frame {self.frame_size}")

    @property
    def is_whole(self) -> bool:
        return self.box == PixelBox.whole(self.frame_size)


def is_jpeg(data: bytes) -> bool:
    return data[:2] == JPEG_MAGIC


@cache
def _turbojpeg() -> Any | None:
    """PyTurboJPEG's decoder on the system's libturbojpeg, or None (logged once) without them."""
    try:
        import turbojpeg
    except ImportError:
        log.info("PyTurboJPEG is not installed: JPEG frames are decoded whole by OpenCV")
        return None
    try:
        return turbojpeg.TurboJPEG()
    except (OSError, RuntimeError, AttributeError) as exc:
        # no libturbojpeg.so, or one of an API this PyTurboJPEG does not speak
        log.info("libturbojpeg unusable (%s): JPEG frames are decoded whole by OpenCV", exc)
        return None


def jpeg_backend() -> str:
    """``turbojpeg`` when region decodes are available, else ``opencv`` (whole frames)."""
    return "turbojpeg" if _turbojpeg() is not None else "opencv"


# Boxes up to this share of the frame are cropped (the crop's fixed cost is a whole entropy
# pass); larger ones are decoded whole, which is cheaper (module docstring).
CROP_PAYS_FRACTION = 0.15


def decode_jpeg(data: bytes) -> np.ndarray | None:
    """The whole frame, BGR uint8 (None if the bytes do not decode, truncated ones included):
    ``cv2.imdecode``, the instructions of TurboJPEG's whole decode (module docstring)."""
    image = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_COLOR)
    if image is None or image.ndim != 3 or image.shape[2] != 3:
        return None
    return image


def decode_jpeg_region(
    data: bytes,
    box: PixelBox | None,
    *,
    frame_size: tuple[int, int],
    crop_pays_fraction: float = CROP_PAYS_FRACTION,
) -> DecodedRegion | None:
    """The pixels of ``box`` (a box holding it: whole MCUs) of a ``frame_size`` (width, height)
    JPEG; the whole frame when ``box`` is None, larger than ``crop_pays_fraction`` of the frame
    (decoding it whole is faster) or no region decoder is available.  None when
    the bytes do not decode as a whole frame either (corrupt, not a JPEG, another size); a
    scan the crop cannot read is decoded whole, as ``cv2.imdecode`` reads it."""

    def full() -> np.ndarray | None:
        return decode_jpeg(data)

    jpeg = _turbojpeg()
    whole = PixelBox.whole(frame_size)
    if (
        box is None
        or jpeg is None
        or box.width * box.height > crop_pays_fraction * whole.width * whole.height
        or box.width == 0
        or box.height == 0
    ):
        image = decode_jpeg(data)
        if image is None or (image.shape[1], image.shape[0]) != tuple(frame_size):
            return None
        return DecodedRegion(image, whole, (whole.width, whole.height), full)
    try:
        crop, inner = _crop_and_decode(jpeg, data, box, frame_size)
    except OSError as exc:  # corrupt or truncated scan, odd header: as a whole frame
        log.debug("region decode failed (%s); decoding the whole frame", exc)
        return decode_jpeg_region(data, None, frame_size=frame_size)
    return DecodedRegion(crop, inner, (whole.width, whole.height), full)


def _crop_and_decode(
    jpeg: Any, data: bytes, box: PixelBox, frame_size: tuple[int, int]
) -> tuple[np.ndarray, PixelBox]:
    """Losslessly crop whole MCUs around ``box`` (one more on each inner side), decode them and
    return the pixels of the aligned box inside, which equal a full decode's."""
    import turbojpeg

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            width, height, subsample, _ = jpeg.decode_header(data)
        except UserWarning as exc:
            raise OSError(str(exc)) from None
    if (width, height) != tuple(frame_size):
        raise OSError(f"JPEG is {width}x{height}, expected {frame_size[0]}x{frame_size[1]}")

    mcu_w, mcu_h = turbojpeg.tjMCUWidth[subsample], turbojpeg.tjMCUHeight[subsample]
    # the MCU-aligned box holding ``box``; its pixels are exact
    inner = PixelBox(
        box.x0 // mcu_w * mcu_w,
        box.y0 // mcu_h * mcu_h,
        min(width, -(-box.x1 // mcu_w) * mcu_w),
        min(height, -(-box.y1 // mcu_h) * mcu_h),
    )
    # one MCU more where the frame goes on: the chroma upsampling at a crop edge differs.
    # TurboJPEG crops only whole MCUs; a partial last MCU is kept only at the frame's edge.
    full_w, full_h = width - width % mcu_w, height - height % mcu_h
    outer = PixelBox(
        max(0, inner.x0 - mcu_w),
        max(0, inner.y0 - mcu_h),
        width if inner.x1 + mcu_w >= full_w else inner.x1 + mcu_w,
        height if inner.y1 + mcu_h >= full_h else inner.y1 + mcu_h,
    )
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a corrupt scan is an error here, not a warning
        try:
            cropped = jpeg.crop(data, outer.x0, outer.y0, outer.width, outer.height)
            image = jpeg.decode(cropped)
        except UserWarning as exc:
            raise OSError(str(exc)) from None
    if image.shape[:2] != (outer.height, outer.width):
        raise OSError(f"cropped decode is {image.shape[:2]}, expected {outer}")
    rows = slice(inner.y0 - outer.y0, inner.y1 - outer.y0)
    cols = slice(inner.x0 - outer.x0, inner.x1 - outer.x0)
    return np.ascontiguousarray(image[rows, cols]), inner
