"""Checkpoint files (pmmd.model.checkpoint): the content checksum, hostile pickles, configs that are no mapping,
name other files or hold values out of range; each a one-line CheckpointError naming the file, in the library and
in pmmd-predict / pmmd-eval."""

import os
import struct
import subprocess
import sys
import warnings
import zipfile

import cv2
import numpy as np
import pytest
import torch

from pmmd.model import CheckpointError, load_checkpoint, save_checkpoint
from pmmd.model.checkpoint import CheckpointWarning, content_sha256, export_weights, read_checkpoint, with_sha256

pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def saved(model, tmp_path_factory):
    """The small model's checkpoint, written once: (path, its dict as torch loads it)."""
    path = save_checkpoint(tmp_path_factory.mktemp("ckpt") / "m.pt", model)
    return path, torch.load(path, weights_only=True)


def _edited(saved, tmp_path, name, edit, seal=True):
    """A copy of the saved checkpoint changed by ``edit(ckpt, tmp_path)``, with a matching sha256 if ``seal``."""
    ckpt = {k: v for k, v in saved[1].items()}
    ckpt["config"] = {k: (dict(v) if isinstance(v, dict) else v) for k, v in ckpt["config"].items()}
    edit(ckpt, tmp_path)
    torch.save(with_sha256(ckpt) if seal else ckpt, tmp_path / name)
    return tmp_path / name


def _data_span(path, entry):
    """(first byte, size) of a stored zip entry's data in the file."""
    raw = path.read_bytes()
    n, m = struct.unpack("<HH", raw[entry.header_offset + 26:entry.header_offset + 30])
    return entry.header_offset + 30 + n + m, entry.file_size


def test_a_flipped_byte_anywhere_is_refused_or_changes_nothing(saved, tmp_path):
    path, original = saved
    assert original["sha256"] == content_sha256(original)
    with zipfile.ZipFile(path) as z:
        largest = max((i for i in z.infolist() if "/data/" in i.filename), key=lambda i: i.file_size)
    start, size = _data_span(path, largest)
    raw = path.read_bytes()
    inside_a_tensor = start + size // 2
    offsets = [inside_a_tensor, *np.linspace(0, len(raw) - 1, 24).astype(int).tolist()]
    refused = 0
    for k, at in enumerate(offsets):
        bad = bytearray(raw)
        bad[at] ^= 0x10
        flipped = tmp_path / f"flip{k}.pt"
        flipped.write_bytes(bytes(bad))
        try:
            ckpt = read_checkpoint(flipped)
        except CheckpointError as e:
            assert str(e).startswith(str(flipped)) and "\n" not in str(e)
            refused += 1
            continue
        assert ckpt["sha256"] == original["sha256"] == content_sha256(ckpt), at  # loaded: the same content
    assert refused >= 1
    bad = bytearray(raw)
    bad[inside_a_tensor] ^= 0x10
    (tmp_path / "weights.pt").write_bytes(bytes(bad))
    with pytest.raises(CheckpointError, match=r"weights\.pt: its content does not match the 'sha256'"):
        load_checkpoint(tmp_path / "weights.pt")


def test_a_checkpoint_without_a_checksum_loads_with_a_warning_and_export_adds_one(saved, tmp_path):
    old = _edited(saved, tmp_path, "old.pt", lambda c, _: c.pop("sha256"), seal=False)
    with pytest.warns(CheckpointWarning, match=r"old\.pt: no 'sha256'"):
        model = load_checkpoint(old)
    assert not model.training
    with pytest.warns(CheckpointWarning):
        out, _ = export_weights(old, tmp_path / "w.pt")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ckpt = read_checkpoint(out)
    assert ckpt["sha256"] == content_sha256(ckpt) and set(ckpt) == {"model", "config", "format", "sha256"}


class _System:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return os.system, (f"touch {self.marker}",)


class _Run:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return subprocess.run, ([sys.executable, "-c", f"open({str(self.marker)!r}, 'w')"],)


@pytest.mark.parametrize("payload", [_System, _Run])
def test_a_hostile_checkpoint_runs_nothing_and_is_refused_in_one_line(payload, tmp_path, capsys):
    from pmmd.cli.predict import main

    marker = tmp_path / "ran"
    for name, obj in (("inside.pt", {"model": {}, "config": payload(marker)}), ("whole.pt", payload(marker))):
        torch.save(obj, tmp_path / name)
        with pytest.raises(CheckpointError) as e:
            read_checkpoint(tmp_path / name)
        text = str(e.value)
        assert text.startswith(f"{tmp_path / name}: refused: its pickle names ") and "\n" not in text
        assert "weights_only" not in text and "\x1b" not in text
        assert not marker.exists()
    cv2.imwrite(str(tmp_path / "a.png"), np.zeros((32, 48, 3), np.uint8))
    capsys.readouterr()
    assert main([str(tmp_path / "a.png"), "--checkpoint", str(tmp_path / "inside.pt"), "--out",
                 str(tmp_path / "o"), "--no-render"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("pmmd-predict: ") and err.count("\n") == 1 and "weights_only" not in err
    assert not marker.exists()


def _set(section, key, value):
    return lambda c, _: c["config"][section].__setitem__(key, value)


REFUSED = {  # what a checkpoint holds -> what the one-line error says after the file name
    "a config name instead of a config": (lambda c, _: c.__setitem__("config", "model_small"),
                                          "'config' is str, not a mapping"),
    "a list instead of a config": (lambda c, _: c.__setitem__("config", ["model_small"]),
                                   "'config' is list, not a mapping"),
    "a config that names another file": (lambda c, d: c["config"].__setitem__("base", str(d / "other.yaml")),
                                         "'config' names base"),
    "weights that are no state dict": (lambda c, _: c.__setitem__("model", 5), "'model' is not a state dict"),
    "a state dict with number keys": (lambda c, _: c.__setitem__("model", {1: torch.zeros(1)}),
                                      "'model' is not a state dict"),
    "a list where a number belongs": (lambda c, _: c["config"].__setitem__("canonical_focal", [1000.0]),
                                      "model config key 'canonical_focal' must be a number in"),
    "a list where a loss weight belongs": (_set("losses", "j2d", [4.0]), "model config key 'losses.j2d' must be"),
    "a negative loss weight": (_set("losses", "j2d", -1.0), "model config key 'losses.j2d' must be a number in"),
    "a layer too wide to allocate": (_set("smpl_head", "hidden", 10 ** 7),
                                     "model config key 'smpl_head.hidden' must be an integer in [1, 16384]"),
    "more detections than a prediction file holds": (_set("box_head", "detections_per_img", 10 ** 6),
                                                     "model config key 'box_head.detections_per_img' must be an "
                                                     "integer in [1, 1000]"),
    "GroupNorm groups that do not divide the channels": (_set("depth_head", "groups", 7),
                                                         "its config builds no model (num_channels (32) must be"),
    "a string for a switch": (_set("ablation", "cp_roi_align", "no"),
                              "model config key 'ablation.cp_roi_align' must be true or false"),
}


@pytest.mark.parametrize("case", REFUSED)
def test_checkpoint_configs_that_are_no_mapping_name_files_or_hold_bad_values_are_refused(case, saved, tmp_path):
    edit, says = REFUSED[case]
    (tmp_path / "other.yaml").write_text("smpl_head: {hidden: 8}\n")
    path = _edited(saved, tmp_path, "bad.pt", edit)
    with pytest.raises(CheckpointError) as e:
        load_checkpoint(path)
    assert str(e.value).startswith(f"{path}: {says}"), str(e.value)
    assert "\n" not in str(e.value)


def test_a_config_without_losses_or_naming_backbone_weights_loads_the_same_model(saved, model, tmp_path):
    """The config is merged over the schema (losses default), and its backbone.weights is never read."""
    for name, edit in (("no_losses.pt", lambda c, _: c["config"].pop("losses")),
                       ("weights.pt", _set("backbone", "weights", str(tmp_path / "missing.pth")))):
        again = load_checkpoint(_edited(saved, tmp_path, name, edit))
        assert again.config["backbone"]["weights"] is None
        for (k, a), b in zip(model.state_dict().items(), again.state_dict().values()):
            assert torch.equal(a, b), k


def test_pmmd_predict_and_pmmd_eval_refuse_bad_checkpoints_in_one_line(saved, agora_sample, tmp_path, capsys):
    from pmmd.cli.eval import main as eval_main
    from pmmd.cli.predict import main as predict_main

    cv2.imwrite(str(tmp_path / "a.png"), np.zeros((32, 48, 3), np.uint8))
    for case in ("a config name instead of a config", "weights that are no state dict",
                 "a list where a number belongs"):
        path = _edited(saved, tmp_path, "bad.pt", REFUSED[case][0])
        capsys.readouterr()
        assert predict_main([str(tmp_path / "a.png"), "--checkpoint", str(path), "--out", str(tmp_path / "o"),
                             "--no-render"]) == 2
        assert eval_main(["--data", str(agora_sample), "--checkpoint", str(path), "--out", str(tmp_path / "e"),
                          "--no-progress", "--no-plots"]) == 2
        err = capsys.readouterr().err.splitlines()
        assert [line.split(": ")[:2] for line in err] == [["pmmd-predict", str(path)], ["pmmd-eval", str(path)]], err
    old = _edited(saved, tmp_path, "old.pt", lambda c, _: c.pop("sha256"), seal=False)
    assert predict_main([str(tmp_path / "a.png"), "--checkpoint", str(old), "--out", str(tmp_path / "o"),
                         "--no-render"]) == 0
    err = capsys.readouterr().err
    assert err == f"pmmd-predict: warning: {old}: no 'sha256' of its content, so a damaged byte would go unnoticed " \
                  f"(write it again with pmmd-train export to add one)\n"
