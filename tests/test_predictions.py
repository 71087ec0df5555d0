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


def _valid_doc():
    rng = np.random.default_rng(2)
    person = {k: (np.asarray(v).tolist() if not isinstance(v, float) else v) for k, v in _person(rng).items()}
    return {"format": "pmmd-predictions", "version": 1, "source": "a/b.png", "dataset": "agora",
            "image_size": [720, 1280], "K": [[1000.0, 0, 640], [0, 1000.0, 360], [0, 0, 1]], "persons": [person],
            "model": {}}


def _in_person(key, value):
    return lambda d: d["persons"][0].__setitem__(key, value)


MALFORMED = {  # a change to a valid file -> what the one-line error says after the file name
    "persons is a number": (lambda d: d.__setitem__("persons", 5), "'persons' must be a list of persons, got 5"),
    "image_size is a number": (lambda d: d.__setitem__("image_size", 5), "'image_size' must be [H, W]"),
    "image_size of fractions": (lambda d: d.__setitem__("image_size", [720.5, 1280]), "'image_size' must be [H, W]"),
    "source is a list": (lambda d: d.__setitem__("source", ["a.png"]), "'source' must be the image's path"),
    "K holds NaN": (lambda d: d["K"][0].__setitem__(0, float("nan")), "'K' must be 3 x 3 numbers"),
    "K is no intrinsics": (lambda d: d["K"].__setitem__(2, [1, 0, 1]), "'K' must be intrinsics"),
    "a person is a number": (lambda d: d.__setitem__("persons", [5]), "person 0 must be an object, got 5"),
    "transl holds NaN": (_in_person("transl", [float("nan"), 0.0, 5.0]),
                         "person 0 'transl' must be 3 numbers of magnitude <= 1e+06, got [nan, 0.0, 5.0]"),
    "body_pose holds an infinity": (_in_person("body_pose", [float("inf")] * 69), "person 0 'body_pose' must be"),
    "pelvis beyond the limit": (_in_person("pelvis", [0.0, 0.0, 1e300]), "person 0 'pelvis' must be"),
    "score is a string": (_in_person("score", "0.9"), "person 0 'score' must be a number"),
    "score is a bool": (_in_person("score", True), "person 0 'score' must be a number"),
    "betas nested": (_in_person("betas", [[0.0] * 10]), "person 0 'betas' must be 10 or 11 numbers"),
    "gender unknown": (_in_person("gender", "robot"), "person 0 'gender' must be one of neutral, male, female"),
    "another key of strings": (_in_person("note", ["a", "b"]), "person 0 'note' is a list but not an array"),
}


@pytest.mark.parametrize("case", MALFORMED)
def test_malformed_values_are_one_line_errors_naming_the_file_and_key(case, tmp_path):
    change, says = MALFORMED[case]
    doc = _valid_doc()
    change(doc)
    path = tmp_path / "a__b.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(PredictionFormatError) as e:
        read_prediction_file(path)
    assert str(e.value).startswith(f"{path}: {says}"), str(e.value)
    assert "\n" not in str(e.value)


def test_files_beyond_the_limits_are_refused_before_their_persons_are_used(tmp_path):
    from pmmd.predictions import MAX_FILE_BYTES, MAX_PERSONS

    doc = _valid_doc()
    doc["persons"] = doc["persons"] * (MAX_PERSONS + 1)
    crowd = tmp_path / "crowd.json"
    crowd.write_text(json.dumps(doc))
    with pytest.raises(PredictionFormatError, match=rf"crowd\.json: 'persons' holds {MAX_PERSONS + 1} persons, "
                                                    rf"more than the {MAX_PERSONS} a file may hold"):
        read_prediction_file(crowd)
    doc["persons"] = doc["persons"][:MAX_PERSONS]
    crowd.write_text(json.dumps(doc))
    assert len(read_prediction_file(crowd)["persons"]) == MAX_PERSONS
    huge = tmp_path / "huge.json"
    with open(huge, "wb") as f:
        f.truncate(MAX_FILE_BYTES + 1)  # sparse: nothing to parse before the size is checked
    with pytest.raises(PredictionFormatError, match=rf"huge\.json: {MAX_FILE_BYTES + 1} bytes, more than the "
                                                    rf"{MAX_FILE_BYTES} a prediction file may hold"):
        read_prediction_file(huge)


def test_two_files_of_one_source_are_an_error_naming_both(tmp_path):
    K = np.eye(3)
    write_predictions(tmp_path, "a/b.png", K, (4, 4), [])
    (tmp_path / "copy.json").write_text((tmp_path / "a__b.json").read_text())
    with pytest.raises(PredictionFormatError, match=r"a__b\.json and copy\.json both hold predictions for source "
                                                    r"'a/b\.png'"):
        list(read_predictions(tmp_path))
