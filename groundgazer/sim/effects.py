"""Image formation after ray casting: colours, laser light, light fall-off, occluders, noise, JPEG.

Every function takes its random numbers from the generator it is given, so a
frame is a pure function of (seed, frame index).  Arrays are float32 BGR
``(H, W, 3)`` in DN until ``to_uint8``.
"""

from __future__ import annotations

import math
import threading

import cv2
import numpy as np

from groundgazer.sim.presets import SimConfig

INTRUDER_BGR = (30.0, 29.0, 33.0)

_BANK_SLACK = 1 << 20
_BANK_LOCK = threading.Lock()
_bank: np.ndarray | None = None


def standard_normal(shape: tuple[int, ...], rng: np.random.Generator) -> np.ndarray:
    """Standard normal float32 noise of ``shape`` (read-only), cut at a random place from a shared bank.

    Drawing 7 million normals costs ~0.17 s; a window into a fixed bank of them
    costs nothing, and a random offset among a million makes frames independent
    for every practical purpose.
    """
    global _bank
    count = int(np.prod(shape))
    with _BANK_LOCK:
        if _bank is None or _bank.size < count + _BANK_SLACK:
            bank = np.random.default_rng(0xB4A4).standard_normal(
                count + _BANK_SLACK, dtype=np.float32
            )
            bank.flags.writeable = False
            _bank = bank
        bank = _bank
    offset = int(
        rng.integers(0, _BANK_SLACK)
    )  # independent of the bank's size: frames stay reproducible
    return bank[offset : offset + count].reshape(shape)


def vignetting_field(cos_off_axis: np.ndarray, strength: float) -> np.ndarray | None:
    """Lens fall-off, float32 ``(H, W)``: 1 on the axis, ``1 - strength`` at 90 deg off axis (None if 0)."""
    if strength <= 0:
        return None
    angle = np.arccos(np.clip(cos_off_axis, -1.0, 1.0)) / (np.pi / 2)
    return np.clip(1.0 - strength * angle * angle, 0.05, 1.0).astype(np.float32)


def illumination_field(
    size: tuple[int, int], *, amplitude: float, drift_hz: float, t: float, seed: int
) -> np.ndarray | None:
    """Smooth uneven light, float32 ``(H, W)`` around 1 (+-amplitude), slowly drifting with time t (s)."""
    if amplitude <= 0:
        return None
    width, height = size
    rng = np.random.default_rng([int(seed), 0x119])
    coarse_w, coarse_h = max(2, width // 16), max(2, height // 16)
    u = (np.arange(coarse_w) + 0.5) / coarse_w
    v = (np.arange(coarse_h) + 0.5) / coarse_h
    uu, vv = np.meshgrid(u, v)
    field = np.zeros_like(uu)
    for _ in range(4):
        frequency = rng.uniform(0.3, 1.3)
        direction = rng.uniform(0, 2 * np.pi)
        phase = rng.uniform(0, 2 * np.pi) + 2 * np.pi * drift_hz * t * rng.uniform(0.5, 1.5)
        field += np.cos(
            2 * np.pi * frequency * (uu * np.cos(direction) + vv * np.sin(direction)) + phase
        )
    field = (
        1.0 + amplitude * field / 2.0
    )  # four unit cosines: std ~1.4, keep peaks near +-amplitude
    return cv2.resize(field.astype(np.float32), (width, height), interpolation=cv2.INTER_CUBIC)


def speckle_factors(
    laser_index: np.ndarray, size: tuple[int, int], contrast: float, rng: np.random.Generator
) -> np.ndarray:
    """Multiplicative speckle (float32 ``(N,)``, mean ~1) for the laser pixels at flat ``laser_index``.

    Grains of about two pixels: white noise blurred over the laser's bounding box.
    """
    if contrast <= 0 or laser_index.size == 0:
        return np.ones(laser_index.size, dtype=np.float32)
    width = size[0]
    rows, cols = np.divmod(laser_index, width)
    r0, c0 = rows.min(), cols.min()
    noise = standard_normal((int(rows.max() - r0 + 1), int(cols.max() - c0 + 1)), rng)
    sigma = 0.8
    grain = cv2.GaussianBlur(noise, (0, 0), sigma)
    grain = grain * np.float32(2.0 * math.sqrt(math.pi) * sigma)  # back to unit std after the blur
    values = grain[rows - r0, cols - c0]
    return np.clip(1.0 + contrast * values, 0.0, None).astype(np.float32)


def laser_colours(cfg: SimConfig) -> np.ndarray:
    """float32 ``(4, 3)``: BGR DN added at the line core on blue, white, ink and object surfaces."""
    ink = np.asarray(cfg.laser_ink_bgr, dtype=np.float32)
    return np.stack(
        [
            np.asarray(cfg.laser_blue_bgr, dtype=np.float32),
            np.asarray(cfg.laser_white_bgr, dtype=np.float32),
            ink,
            ink * np.float32(0.8),
        ]
    )


def blend_intruders(
    image: np.ndarray, coverage: np.ndarray, gain: np.ndarray | None, *, shade: float = 1.0
) -> None:
    """Paint the intruders' coverage (``(H, W)`` 0..1, slightly defocused) over ``image`` in place.

    ``gain`` (``(H, W)`` or None): the light and lens fall-off the intruders are seen under.
    """
    soft = cv2.GaussianBlur(coverage, (0, 0), 1.5)
    colour = np.asarray(INTRUDER_BGR, dtype=np.float32) * np.float32(shade)
    colour_field = gain[..., None] * colour if gain is not None else colour
    alpha = soft[..., None]
    image *= 1.0 - alpha
    image += alpha * colour_field


def lens_blur(image: np.ndarray, sigma_px: float) -> np.ndarray:
    """The lens' point spread: a Gaussian of ``sigma_px`` (symmetric, so nothing moves)."""
    if sigma_px <= 0:
        return image
    return cv2.GaussianBlur(image, (0, 0), sigma_px, borderType=cv2.BORDER_REPLICATE)


def mosaic_rggb(image: np.ndarray) -> np.ndarray:
    """The photosites of an RGGB colour filter array: float32 ``(H, W)`` from BGR ``(H, W, 3)``.

    Row 0 reads R G R G ..., row 1 G B G B ... (OpenCV's ``COLOR_BayerBG2BGR`` layout).
    """
    raw = np.empty(image.shape[:2], dtype=np.float32)
    raw[0::2, 0::2] = image[0::2, 0::2, 2]
    raw[0::2, 1::2] = image[0::2, 1::2, 1]
    raw[1::2, 0::2] = image[1::2, 0::2, 1]
    raw[1::2, 1::2] = image[1::2, 1::2, 0]
    return raw


def demosaic(raw: np.ndarray) -> np.ndarray:
    """uint8 RGGB photosites ``(H, W)`` -> BGR ``(H, W, 3)`` by OpenCV's bilinear demosaicing."""
    return np.asarray(cv2.cvtColor(raw, cv2.COLOR_BayerBG2BGR))


def add_sensor_noise(
    image: np.ndarray, *, read_dn: float, shot_dn: float, rng: np.random.Generator
) -> None:
    """Gaussian shot + read noise per channel, in place: variance = read_dn^2 + shot_dn * signal."""
    if read_dn <= 0 and shot_dn <= 0:
        return
    variance = np.multiply(image, np.float32(shot_dn))  # the image is never negative here
    variance += np.float32(read_dn * read_dn)
    np.sqrt(variance, out=variance)
    variance *= standard_normal(image.shape, rng)
    image += variance


def to_uint8(image: np.ndarray) -> np.ndarray:
    """Round (to nearest) and saturate float DN to uint8; ``image`` is clobbered."""
    np.maximum(image, np.float32(0.0), out=image)
    return np.asarray(cv2.convertScaleAbs(image))  # saturate_cast<uchar>: rounds, clips at 255


def jpeg_round_trip(image: np.ndarray, quality: int) -> np.ndarray:
    """Encode as JPEG at ``quality`` and decode again (what a camera stream delivers)."""
    ok, encoded = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:  # pragma: no cover - OpenCV always encodes a uint8 BGR image
        raise RuntimeError("JPEG encoding failed")
    return np.asarray(cv2.imdecode(encoded, cv2.IMREAD_COLOR))
