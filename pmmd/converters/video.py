"""Frames straight from a dataset's video files (Human3.6M MP4, MPI-INF-3DHP AVI) with OpenCV's reader.

Decoding is sequential: frames are grabbed in order and only the wanted ones are retrieved (decoded to pixels and
converted to RGB), so every 5th frame of a video costs one full demux plus one decode per kept frame, and no
intermediate image folder is ever written. Seeking (``CAP_PROP_POS_FRAMES``) is avoided on purpose: on MP4 / AVI
with sparse key frames OpenCV's seek lands on the previous key frame for some backends, which silently shifts
frames against their poses.
"""

from __future__ import annotations

import os
from typing import Iterable, Iterator

import cv2
import numpy as np

from pmmd import runtime


class VideoError(Exception):
    """A video that cannot be opened or decoded; ``path`` and ``reason`` (one line) name the problem."""

    def __init__(self, path: str | os.PathLike, reason: str) -> None:
        super().__init__(f"{path}: {reason}")
        self.path = str(path)
        self.reason = reason


def _open(path: str | os.PathLike) -> cv2.VideoCapture:
    runtime.quiet_ffmpeg()  # FFmpeg's own complaints on stderr: the reason reaches the reject ledger as VideoError
    if not os.path.isfile(path):
        raise VideoError(path, "video file not found")
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        cap.release()
        raise VideoError(path, "OpenCV cannot open the video (not a video file, or a codec it lacks)")
    return cap


def frame_count(path: str | os.PathLike) -> int:
    """Number of frames in the video, counted by grabbing every frame (container headers may be wrong or
    missing: a truncated MP4 still announces its original length). ``VideoError`` if it does not open or
    holds no decodable frame."""
    cap = _open(path)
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
    """(index, RGB uint8 frame) for each wanted 0-based frame index, in increasing order, decoded sequentially.

    Indices beyond the video's end are not yielded (the caller sees which are missing); duplicates and negative
    indices are ignored. ``VideoError`` if the video does not open, or a frame that was grabbed cannot be decoded.
    """
    wanted = sorted({int(i) for i in indices if int(i) >= 0})
    if not wanted:
        return
    cap = _open(path)
    try:
        pos, k = 0, 0
        while k < len(wanted):
            if not cap.grab():
                return  # end of the video
            if pos == wanted[k]:
                ok, bgr = cap.retrieve()
                if not ok or bgr is None:
                    raise VideoError(path, f"frame {pos} does not decode")
                yield pos, cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
                k += 1
            pos += 1
    finally:
        cap.release()
