"""The converters' area downscale (conversion fixed costs): the 3:2 kernel returns exactly what
cv2.INTER_AREA returns, other ratios go to OpenCV, and the stored image of a 3:2 source is OpenCV's."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from pmmd.converters.images import load_image
from pmmd.converters import resize as R


def _area(img: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    return cv2.resize(img, (size[1], size[0]), interpolation=cv2.INTER_AREA)


@pytest.mark.parametrize("shape", [(1080, 1920, 3), (1920, 1080, 3), (96, 54, 3), (3, 3, 3), (30, 45, 4),
                                   (30, 45, 1), (30, 45, 2), (60, 90)])
def test_3to2_kernel_is_inter_area(shape):
    rng = np.random.default_rng(sum(shape))
    img = rng.integers(0, 256, shape, dtype=np.uint8)
    img[: shape[0] // 3] = 255  # saturated and flat areas next to noise: the rounding at both ends
    img[-(shape[0] // 3):, : shape[1] // 2] = 0
    size = (2 * shape[0] // 3, 2 * shape[1] // 3)
    got, want = R.area_resize(img, size), _area(img, size)
    assert got.shape == want.shape and got.dtype == np.uint8
    assert np.array_equal(got, want), f"max |diff| {np.abs(got.astype(int) - want).max()}"


def test_3to2_takes_the_kernel(monkeypatch):
    """The 3:2 case does not call OpenCV (else the speed-up is gone), other ratios do."""
    calls, resize = [], cv2.resize
    monkeypatch.setattr(R.cv2, "resize", lambda img, dsize, **kw: calls.append(dsize) or resize(img, dsize, **kw))
    img = np.random.default_rng(0).integers(0, 256, (30, 45, 3), dtype=np.uint8)
    R.area_resize(img, (20, 30))
    assert calls == []
    R.area_resize(img, (24, 36))  # 5:4
    R.area_resize(img[:, ::-1], (20, 30))  # a view OpenCV handles: not C-contiguous
    assert calls == [(36, 24), (30, 20)]


@pytest.mark.parametrize("shape,size", [((30, 45, 3), (24, 36)), ((31, 47, 3), (20, 31)), ((90, 60, 3), (30, 20)),
                                        ((32, 48), (20, 30))])
def test_other_ratios_are_opencvs(shape, size):
    img = np.random.default_rng(1).integers(0, 256, shape, dtype=np.uint8)
    assert np.array_equal(R.area_resize(img, size), _area(img, size))


def test_load_image_3to2_is_decode_then_inter_area(tmp_path):
    """A 1080 x 1920 portrait JPEG (3DPW's frames) is stored at 1280 x 720 with exactly OpenCV's pixels."""
    rng = np.random.default_rng(2)
    img = cv2.GaussianBlur(rng.integers(0, 256, (1920, 1080, 3), dtype=np.uint8), (0, 0), 3)
    path = tmp_path / "image_00000.jpg"
    assert cv2.imwrite(str(path), img, [cv2.IMWRITE_JPEG_QUALITY, 95])
    got, size = load_image(path, 1280)
    rgb = cv2.cvtColor(cv2.imread(str(path), cv2.IMREAD_COLOR | cv2.IMREAD_IGNORE_ORIENTATION), cv2.COLOR_BGR2RGB)
    assert size == (1920, 1080) and got.shape == (1280, 720, 3)
    assert np.array_equal(got, _area(rgb, (1280, 720)))
