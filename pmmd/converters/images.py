"""Source images: checked for truncation, decoded to RGB and downscaled to the stored size (long side at most
``--max-long-side``), or an :class:`ImageError` naming the reject reason."""

from __future__ import annotations

import io
import os
from pathlib import Path

import cv2
import numpy as np

from pmmd.converters.arguments import DEFAULT_MAX_LONG_SIDE
from pmmd.converters.resize import area_resize
from pmmd.converters.timers import Timer


class ImageError(Exception):
    """An image that cannot be used; ``reason`` is the reject code ('missing_image', 'unreadable_image', ...)."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


def stored_size(height: int, width: int, max_long_side: int | None) -> tuple[int, int]:
    """(H, W) an image of ``height`` x ``width`` is stored at: scaled down (never up) to the long-side cap."""
    if not max_long_side or max(height, width) <= max_long_side:
        return int(height), int(width)
    s = max_long_side / max(height, width)
    return max(1, round(height * s)), max(1, round(width * s))


_JPEG_SOI, _JPEG_EOI = b"\xff\xd8", b"\xff\xd9"
_PNG_SIG, _PNG_IEND = b"\x89PNG\r\n\x1a\n", b"IEND\xaeB`\x82"


def _kind(data: bytes) -> str | None:
    return "JPEG" if data.startswith(_JPEG_SOI) else "PNG" if data.startswith(_PNG_SIG) else None


def _ends_complete(data: bytes) -> bool:
    """The bytes end with JPEG's end-of-image marker or PNG's IEND chunk (trailing zero padding allowed)."""
    return data.rstrip(b"\0").endswith(_JPEG_EOI if data.startswith(_JPEG_SOI) else _PNG_IEND)


def incomplete_image(data: bytes) -> str | None:
    """Why the bytes of a JPEG or PNG file (told apart by content, not by name: AGORA ``.png`` files may hold JPEG
    data) are incomplete, or None. OpenCV decodes a truncated file with only a libjpeg / libpng warning and fills
    the missing rows with grey, so a file must end with JPEG's end-of-image marker or PNG's IEND chunk. A file that
    does not (data appended after the end, e.g. camera trailers) is decoded by Pillow, which raises on truncation."""
    kind = _kind(data)
    if kind is None or _ends_complete(data):
        return None  # another format (OpenCV's decoder decides), or complete
    from PIL import Image, ImageFile  # slow path, rare: torchvision's dependency

    before, ImageFile.LOAD_TRUNCATED_IMAGES = ImageFile.LOAD_TRUNCATED_IMAGES, False
    try:
        with Image.open(io.BytesIO(data)) as im:
            im.load()
    except (OSError, EOFError) as e:  # 'image file is truncated (n bytes not processed)'
        if isinstance(e, EOFError) or "truncated" in str(e):
            return f"truncated {kind} data ({len(data)} bytes, no end-of-image marker; {e})"
    except Exception:  # not an image at all: OpenCV's decoder fails next ('unreadable_image')
        pass
    finally:
        ImageFile.LOAD_TRUNCATED_IMAGES = before
    return None


# Decoded straight into RGB where OpenCV can (>= 4.10: the codec writes RGB, no extra pass over the pixels).
_DECODES_RGB = hasattr(cv2, "IMREAD_COLOR_RGB")
_READ_FLAGS = (cv2.IMREAD_COLOR_RGB if _DECODES_RGB else cv2.IMREAD_COLOR) | cv2.IMREAD_IGNORE_ORIENTATION


def load_image(path: str | os.PathLike, max_long_side: int | None = DEFAULT_MAX_LONG_SIDE
               ) -> tuple[np.ndarray, tuple[int, int]]:
    """RGB uint8 image at the stored resolution and the (H, W) of the file.

    Raises :class:`ImageError` ('missing_image', 'truncated_image' (:func:`incomplete_image`), 'unreadable_image').
    Downscaling (:func:`downscale_to_stored`) is ``cv2.INTER_AREA``'s pixel-area average, which is pixel-area
    aligned, so K and 2D points scale by exactly (W'/W, H'/H) (docs/conventions.md).
    """
    p = Path(path)
    if not p.is_file():
        raise ImageError("missing_image", f"image file not found: {p}")
    try:
        data = p.read_bytes()
    except OSError as e:
        raise ImageError("unreadable_image", f"cannot read {p}: {e.strerror or e}") from None
    if not data:
        raise ImageError("unreadable_image", f"empty image file (0 bytes): {p}")
    with Timer("image_check"):
        problem = incomplete_image(data)
    if problem:
        raise ImageError("truncated_image", f"{p}: {problem}")
    with Timer("png_decode"):
        try:
            img = cv2.imdecode(np.frombuffer(data, np.uint8), _READ_FLAGS)
        except cv2.error:  # OpenCV asserts on some malformed headers instead of returning None
            img = None
    if img is None:
        raise ImageError("unreadable_image", f"image does not decode: {p}")
    h, w = img.shape[:2]
    img = downscale_to_stored(img, max_long_side)  # per channel: the same pixels in either channel order
    if not _DECODES_RGB:
        with Timer("resize"):
            img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB, dst=img)
    return img, (h, w)


def downscale_to_stored(image: np.ndarray, max_long_side: int | None) -> np.ndarray:
    """``image`` at its :func:`stored_size` by pixel-area averaging (:func:`pmmd.converters.resize.area_resize`,
    ``cv2.INTER_AREA``'s result), or ``image`` itself if it is small enough."""
    h, w = image.shape[:2]
    H, W = stored_size(h, w, max_long_side)
    if (H, W) == (h, w):
        return image
    with Timer("resize"):
        return area_resize(image, (H, W))
