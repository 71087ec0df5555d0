"""Every converter's sources (docs/shard-format.md, "Sources"): relative to --root, an image as its file's path, a
frame decoded from a video as ``<video>#<0-based frame, 6 digits>`` through one helper (pmmd.record.frame_source),
in the records and in the ledger alike."""

from __future__ import annotations

import re

import pytest

from pmmd.converters import CONVERTERS
from pmmd.converters.common import clean_relative
from pmmd.record import frame_source, split_frame_source
from pmmd.shards import read_ledger

from shards_helpers import written_sources

FRAME = re.compile(r"[^#]+\.(?:mp4|avi)#\d{6}")  # the one form of a video frame's source
VIDEO_CONVERTERS = {"h36m", "mpi-inf-3dhp"}  # their --sample converts video frames (3DHP: the train split)


def test_frame_source_form():
    assert frame_source("S1/Videos/Walking.54138969.mp4", 20) == "S1/Videos/Walking.54138969.mp4#000020"
    assert split_frame_source("S1/Videos/Walking.54138969.mp4#000020") == ("S1/Videos/Walking.54138969.mp4", 20)
    assert split_frame_source(frame_source("v.avi", 1234567)) == ("v.avi", 1234567)
    for other in ("images/train/a.png", "a#b.png", "v.mp4#12"):
        assert split_frame_source(other) == (other, None)
    assert sorted(frame_source("v.mp4", k) for k in (100, 20, 3)) == [frame_source("v.mp4", k) for k in (3, 20, 100)]


@pytest.mark.parametrize("dataset", sorted(CONVERTERS))
def test_every_converter_writes_one_source_form(dataset, tmp_path):
    from pmmd.cli.prepare import main

    out = tmp_path / "out"
    assert main([dataset, "--sample", "--out", str(out), "--no-progress"]) == 0
    written = written_sources(out)
    sources = written + [r["source"] for r in read_ledger(out / "rejects.jsonl")]
    assert written
    for s in sources:
        video, frame = split_frame_source(s)
        assert clean_relative(video) == video, s
        if "#" in s:
            assert FRAME.fullmatch(s) and frame_source(video, frame) == s, s
    if dataset in VIDEO_CONVERTERS:
        assert all(FRAME.fullmatch(s) for s in written), written[:3]
    else:
        assert not any(split_frame_source(s)[1] is not None for s in sources)
