"""Prediction files (pmmd.predictions): round trip and clear errors on malformed files."""

import json
import re

import numpy as np
import pytest

from pmmd.predictions import PredictionFormatError, file_name, read_prediction_file, read_predictions, write_predictions


def _person(rng):
    return {"bbox": rng.uniform(0, 100, 4), "score": 0.9, "global_orient": rng.normal(size=3),
            "body_pose": rng.normal(size=69), "betas": rng.normal(size=10), "transl": rng.normal(size=3),
            "pelvis": rng.normal(size=3)}


def test_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    persons = [_person(rng), _person(rng)]
    K = np.array([[1000.0, 0, 416], [0, 1000.0, 256], [0, 0, 1]])
    path = write_predictions(tmp_path, "train/a/img_001.png", K, (512, 832), persons, dataset="agora")
    assert path.name == "train__a__img_001.json" == file_name("train/a/img_001.png")
    doc = read_prediction_file(path)
    assert doc["source"] == "train/a/img_001.png" and doc["image_size"] == [512, 832]
    np.testing.assert_array_equal(doc["K"], K)
    for a, b in zip(persons, doc["persons"]):
        for k in a:
            np.testing.assert_array_equal(np.asarray(a[k], np.float64), b[k])
    assert [d["source"] for d in read_predictions(tmp_path)] == ["train/a/img_001.png"]


def test_frames_of_one_video_get_one_file_each(tmp_path):
    """A video frame's source (pmmd.record.frame_source) names a file per frame, as if the video were a folder."""
    K = np.eye(3)
    frames = [f"S1/Videos/Walking.54138969.mp4#{k:06d}" for k in (0, 5, 10)]
    names = [write_predictions(tmp_path, s, K, (100, 100), []).name for s in frames]
    assert names == ["S1__Videos__Walking.54138969__000000.json", "S1__Videos__Walking.54138969__000005.json",
                     "S1__Videos__Walking.54138969__000010.json"]
    assert [d["source"] for d in read_predictions(tmp_path)] == frames


def test_malformed_files_are_named(tmp_path):
    rng = np.random.default_rng(1)
    bad = _person(rng)
    bad["body_pose"] = bad["body_pose"][:63]
    path = write_predictions(tmp_path, "x.png", np.eye(3), (4, 4), [bad])
    with pytest.raises(PredictionFormatError, match=r"x\.json: person 0 'body_pose' has shape"):
        read_prediction_file(path)
    path.write_text(json.dumps({"hello": 1}))
    with pytest.raises(PredictionFormatError, match="not a pmmd prediction file"):
        read_prediction_file(path)
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(PredictionFormatError, match="no prediction files"):
        next(read_predictions(empty))
    with pytest.raises(PredictionFormatError, match="no such prediction folder"):
        next(read_predictions(tmp_path / "missing"))


def test_the_format_page_lists_what_the_code_writes_and_checks(tmp_path):
    """docs/predictions-format.md: its key tables are the keys written and checked, its file names file_name's."""
    from pathlib import Path

    from pmmd.predictions import PERSON_KEYS

    text = (Path(__file__).resolve().parents[1] / "docs" / "predictions-format.md").read_text(encoding="utf-8")
    top, person = text.split("Per person", 1)
    person = person.split("## Units", 1)[0]
    keys = lambda part: set(re.findall(r"^\| `(\w+)` \|", part, re.M))  # noqa: E731
    written = json.loads(write_predictions(tmp_path, "a/b.png", np.eye(3), (4, 4), []).read_text())
    assert keys(top) == set(written)
    assert keys(person) == set(PERSON_KEYS) | {"betas", "gender"}
    examples = re.findall(r"`([^`]+)` → `([^`]+\.json)`", text)
    assert len(examples) == 2 and all(file_name(source) == name for source, name in examples), examples
