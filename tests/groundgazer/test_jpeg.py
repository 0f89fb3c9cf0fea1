"""JPEG decodes: TurboJPEG's pixels equal OpenCV's, a region's pixels equal the whole frame's,
OpenCV without the binding, and a broken JPEG an unreadable frame with a reason."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from groundgazer import jpeg
from groundgazer.jpeg import DecodedRegion, PixelBox, decode_jpeg, decode_jpeg_region
from groundgazer.sources import ImageFolderSource, SourceFrame

SIZE = (320, 240)  # width, height


@pytest.fixture(scope="module")
def frame_jpeg() -> tuple[np.ndarray, bytes]:
    """A textured colour frame (smooth shading plus noise) at quality 90, 4:2:0 as cameras send."""
    rng = np.random.default_rng(7)
    v, u = np.mgrid[0 : SIZE[1], 0 : SIZE[0]]
    base = np.stack([u % 97 * 2, v % 61 * 4, (u + v) % 255], axis=2).astype(np.float64)
    image = np.clip(base + rng.normal(0, 12, base.shape), 0, 255).astype(np.uint8)
    ok, data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 90])
    assert ok
    return image, data.tobytes()


def opencv_decode(data: bytes) -> np.ndarray:
    return cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_COLOR)


needs_turbojpeg = pytest.mark.skipif(
    jpeg.jpeg_backend() != "turbojpeg", reason="PyTurboJPEG or libturbojpeg not installed"
)


@needs_turbojpeg
def test_turbojpeg_decodes_the_pixels_opencv_decodes(frame_jpeg) -> None:
    """The crop's decoder (the system's libturbojpeg) and OpenCV's bundled one agree."""
    _, data = frame_jpeg
    turbo = jpeg._turbojpeg()
    assert turbo is not None
    np.testing.assert_array_equal(turbo.decode(data), opencv_decode(data))


@needs_turbojpeg
@pytest.mark.parametrize(
    "box",
    [
        PixelBox(16, 16, 64, 48),  # whole MCUs inside
        PixelBox(5, 9, 77, 101),  # not aligned: widened to whole MCUs
        PixelBox(0, 0, 40, 40),  # at the top-left edge
        PixelBox(250, 190, 320, 240),  # at the bottom-right edge
    ],
)
def test_region_pixels_equal_the_whole_frames(frame_jpeg, box: PixelBox) -> None:
    _, data = frame_jpeg
    region = decode_jpeg_region(data, box, frame_size=SIZE, crop_pays_fraction=1.0)
    assert region is not None and not region.is_whole
    assert region.box.contains(box)
    assert region.box.x0 % 16 == 0 and region.box.y0 % 16 == 0
    np.testing.assert_array_equal(region.image, opencv_decode(data)[region.box.slices])
    np.testing.assert_array_equal(region.full(), opencv_decode(data))


@needs_turbojpeg
def test_a_large_region_is_decoded_whole(frame_jpeg) -> None:
    """A crop costs a whole entropy pass: a box of most of the frame is decoded whole."""
    _, data = frame_jpeg
    region = decode_jpeg_region(data, PixelBox(0, 0, 300, 200), frame_size=SIZE)
    assert region is not None and region.is_whole


def test_without_the_binding_frames_are_decoded_whole_by_opencv(frame_jpeg, monkeypatch) -> None:
    _, data = frame_jpeg
    monkeypatch.setattr(jpeg, "_turbojpeg", lambda: None)
    assert jpeg.jpeg_backend() == "opencv"
    region = decode_jpeg_region(data, PixelBox(16, 16, 64, 48), frame_size=SIZE)
    assert region is not None and region.is_whole
    np.testing.assert_array_equal(region.image, opencv_decode(data))
    np.testing.assert_array_equal(decode_jpeg(data), opencv_decode(data))


@pytest.mark.parametrize("backend", ["turbojpeg", "opencv"])
@pytest.mark.parametrize("damage", ["truncated", "corrupt", "header only"])
def test_a_broken_jpeg_is_an_unreadable_frame(
    frame_jpeg, backend: str, damage: str, monkeypatch, tmp_path
) -> None:
    if backend == "opencv":
        monkeypatch.setattr(jpeg, "_turbojpeg", lambda: None)
    elif jpeg.jpeg_backend() != "turbojpeg":
        pytest.skip("PyTurboJPEG or libturbojpeg not installed")
    _, data = frame_jpeg
    broken = {
        "truncated": data[: len(data) // 2],
        "corrupt": data[:200] + bytes(np.random.default_rng(1).integers(0, 256, 4000, np.uint8)),
        "header only": data[:600],
    }[damage]
    assert decode_jpeg(broken) is None
    assert decode_jpeg_region(broken, PixelBox(16, 16, 64, 48), frame_size=SIZE) is None
    (tmp_path / "000000.jpg").write_bytes(data)
    (tmp_path / "000001.jpg").write_bytes(broken)
    frames = list(ImageFolderSource(tmp_path).frames())
    assert frames[0].image is not None and frames[0].error is None
    assert frames[1].image is None
    assert frames[1].error == "000001.jpg: not a decodable image"


def test_pixel_box_covering_and_clipping() -> None:
    box = PixelBox.covering(
        np.array([[10.2, 5.7], [30.9, np.nan], [-4.0, 20.5]]), margin=2, size=SIZE
    )
    assert box == PixelBox(0, 3, 13, 23)
    assert PixelBox.covering(np.full((2, 2), np.nan), margin=1, size=SIZE) is None
    assert PixelBox(0, 0, 10, 10).union(PixelBox(5, 5, 20, 12)) == PixelBox(0, 0, 20, 12)
    with pytest.raises(ValueError, match="x0 <= x1"):
        PixelBox(5, 0, 4, 1)


def test_a_source_frame_hands_over_its_image_or_decodes_the_region(frame_jpeg) -> None:
    image, data = frame_jpeg
    decoded = opencv_decode(data)
    assert SourceFrame(0, 0.0, decoded, encoded=data).decoded(PixelBox(0, 0, 32, 32)) is decoded
    box = PixelBox(16, 16, 48, 48)
    region = SourceFrame(0, 0.0, None, encoded=data).decoded(box)
    assert isinstance(region, DecodedRegion) and region.box.contains(box)
    np.testing.assert_array_equal(region.image, decoded[region.box.slices])
    assert SourceFrame(0, 0.0, None, error="gone").decoded(box) is None
