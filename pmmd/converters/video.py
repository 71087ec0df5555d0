"""Frames read straight from a dataset's video files (MPI-INF-3DHP AVI, Human3.6M MP4) with OpenCV's reader.

Decoding is sequential from the first frame: every frame is grabbed in order and only the wanted ones are
retrieved (decoded to pixels). No seeking (``CAP_PROP_POS_FRAMES``): some backends land on the previous key frame,
which would pair frames with the wrong poses without a sign. No intermediate image folder is written.
"""

from __future__ import annotations

import os
from typing import Iterable, Iterator

import cv2
import numpy as np


class VideoError(Exception):
    """A video that cannot be opened or decoded; ``path`` and a one-line ``reason``."""

    def __init__(self, path: str | os.PathLike, reason: str) -> None:
        super().__init__(f"{path}: {reason}")
        self.path = str(path)
        self.reason = reason


def _capture(path: str | os.PathLike) -> cv2.VideoCapture:
    if not os.path.isfile(path):
        raise VideoError(path, "video file not found")
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        cap.release()
        raise VideoError(path, "OpenCV cannot open it as a video (corrupt, or a codec OpenCV lacks)")
    return cap


def frame_count(path: str | os.PathLike) -> int:
    """Frames of the video, counted by grabbing them all (a truncated file's header still announces its original
    length). ``VideoError`` if it does not open or holds no frame."""
    cap = _capture(path)
    try:
        n = 0
        while cap.grab():
            n += 1
    finally:
        cap.release()
    if n == 0:
        raise VideoError(path, "the video holds no decodable frame")
    return n


def read_frames(path: str | os.PathLike, indices: Iterable[int]) -> Iterator[tuple[int, np.ndarray]]:
    """(index, RGB uint8 frame) for the wanted 0-based indices, increasing, decoded sequentially. Indices past the
    video's end are not yielded (the caller sees which are missing); duplicates and negatives are ignored.
    ``VideoError`` if the video does not open or a grabbed frame does not decode."""
    wanted = sorted({int(i) for i in indices if int(i) >= 0})
    if not wanted:
        return
    cap = _capture(path)
    try:
        pos = k = 0
        while k < len(wanted) and cap.grab():
            if pos == wanted[k]:
                ok, bgr = cap.retrieve()
                if not ok or bgr is None:
                    raise VideoError(path, f"frame {pos} does not decode")
                yield pos, cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
                k += 1
            pos += 1
    finally:
        cap.release()
