"""Batches that plug into torchvision and smplx: labels, device moves, the padded collate, the common joint layout,
and loaders over shards made with real SMPL (the model must be given, and be the same file)."""

from __future__ import annotations

import json
import shutil

import h5py
import numpy as np
import pytest
import torch

from pmmd.data import (COMMON_JOINTS, PERSON_LABEL, Step1CropDataset, Step2Dataset, collate, collate_padded,
                       from_common, to_common, to_device)
from pmmd.data.joints import OPENPOSE_COCO18_NAMES, SMPL24_NAMES, TO_COMMON



@pytest.fixture(scope="module")
def batch(shards):
    d = Step2Dataset(shards, seed=1)
    return collate([d[0], d[3]])


def test_targets_name_label_dataset_and_joint_formats(batch):
    _, targets = batch
    for t in targets:
        assert (t["labels"] == PERSON_LABEL).all() and PERSON_LABEL == 1  # torchvision: 0 is background
        assert t["dataset"] == "agora" and t["joints2d_format"] == "agora_smpl45"
        assert t["joints2d_common"].shape == (len(t["boxes"]), len(COMMON_JOINTS), 3)
        assert t["joints3d_common_valid"].shape == (len(t["boxes"]), len(COMMON_JOINTS))
        # AGORA's 45 SMPL joints fill slots 0-44 and nothing else
        assert not t["joints2d_common_valid"][:, 45:].any() and t["joints3d_common_valid"][:, :45].all()
        np.testing.assert_array_equal(t["joints3d_common"][:, :45].numpy(), t["joints3d"].numpy())


def test_torchvision_mask_rcnn_gets_box_and_mask_losses(batch):
    """A small torchvision Mask R-CNN (ResNet-18 FPN, random weights, 2 classes; its transform halves the 512 x 832
    canvas to keep the test fast) trains on the batch as is."""
    from torchvision.models.detection import MaskRCNN
    from torchvision.models.detection.backbone_utils import resnet_fpn_backbone

    torch.manual_seed(0)
    backbone = resnet_fpn_backbone(backbone_name="resnet18", weights=None, trainable_layers=5)
    model = MaskRCNN(backbone, num_classes=2, min_size=256, max_size=416).train()
    images, targets = batch
    targets = to_device(targets, "cpu")
    losses = model(list(images.float() / 255), [{k: t[k] for k in ("boxes", "labels", "masks")} for t in targets])
    for k in ("loss_classifier", "loss_box_reg", "loss_mask", "loss_objectness", "loss_rpn_box_reg"):
        assert torch.isfinite(losses[k]) and losses[k] > 0, (k, losses)


def test_to_device_moves_every_tensor(batch):
    _, targets = batch
    moved = to_device(targets, "meta")
    for t, m in zip(targets, moved):
        assert m.keys() == t.keys()
        for k, v in m.items():
            assert (v.device.type == "meta") if torch.is_tensor(v) else (v is t[k]), k
    _, padded = collate_padded(list(zip(*batch)))
    assert all(v.device.type == "meta" for v in to_device(padded, "meta").values() if torch.is_tensor(v))


def test_padded_collate(batch):
    images, targets = batch
    counts = [len(t["boxes"]) for t in targets]
    imgs, p = collate_padded(list(zip(images, targets)))
    m = max(counts)
    assert torch.equal(imgs, images) and p["person_valid"].shape == (2, m)
    assert p["num_persons"].tolist() == counts and p["person_valid"].sum(1).tolist() == counts
    assert p["masks"].shape == (2, m, 512, 832) and p["joints2d_common"].shape == (2, m, len(COMMON_JOINTS), 3)
    for b, t in enumerate(targets):
        n = counts[b]
        for k in ("boxes", "betas", "transl_canonical", "masks", "labels"):
            assert torch.equal(p[k][b, :n], t[k]), k
            assert not p[k][b, n:].any(), k  # padding is zero (labels 0 = background)
        assert torch.equal(p["K"][b], t["K"]) and torch.equal(p["depth"][b], t["depth"])
    assert p["dataset"] == ["agora", "agora"]
    _, few = collate_padded(list(zip(images, targets)), max_persons=2)
    assert few["boxes"].shape == (2, 2, 4) and few["num_persons"].tolist() == counts  # the true counts are kept
    assert torch.equal(few["boxes"][0], targets[0]["boxes"][:2])


def test_padded_collate_mixes_datasets(batch, pw3d_sample):
    """One AGORA image (45 native 2D joints) and one 3DPW image (18): the native joints are padded to the batch's
    largest count with a per-image slot mask; the common layout is the same for both."""
    agora = (batch[0][0], batch[1][0])
    pw3d = Step2Dataset(pw3d_sample, seed=1)[0]
    _, p = collate_padded([agora, pw3d])
    (a, b) = agora[1], pw3d[1]
    j2, j3 = a["joints2d"].shape[1], b["joints2d"].shape[1]
    assert (j2, j3) == (45, 18) and p["dataset"] == ["agora", "3dpw"]
    assert p["joints2d_format"] == [a["joints2d_format"], b["joints2d_format"]]
    assert p["joints2d"].shape[2:] == (45, 3) and p["joints3d"].shape[2] == max(a["joints3d"].shape[1],
                                                                                  b["joints3d"].shape[1])
    assert p["joints2d_native_valid"].sum(1).tolist() == [45, 18]
    assert p["joints3d_native_valid"].sum(1).tolist() == [a["joints3d"].shape[1], b["joints3d"].shape[1]]
    for i, t in enumerate((a, b)):
        n, j, j3d = len(t["boxes"]), t["joints2d"].shape[1], t["joints3d"].shape[1]
        assert torch.equal(p["joints2d"][i, :n, :j], t["joints2d"]) and not p["joints2d"][i, :, j:].any()
        assert torch.equal(p["joints3d"][i, :n, :j3d].nan_to_num(7.0), t["joints3d"].nan_to_num(7.0))
        assert torch.equal(p["joints2d_common"][i, :n], t["joints2d_common"])
        assert torch.equal(p["boxes"][i, :n], t["boxes"]) and p["person_valid"][i].sum() == n


def test_common_joint_layout_round_trip():
    from pmmd.data.joints import NUM_COMMON

    assert len(set(COMMON_JOINTS)) == len(COMMON_JOINTS) == NUM_COMMON
    rng = np.random.default_rng(0)
    for fmt, slots in TO_COMMON.items():
        j = len(slots)
        joints = rng.uniform(1, 100, (4, j, 3)).astype(np.float32)
        joints[0, 1, 2] = 0  # an undetected 2D joint (confidence 0)
        joints[1, 2, 0] = np.nan
        common, valid = to_common(joints, fmt, confidence=True, present=np.array([True, True, True, False]))
        assert common.shape == (4, NUM_COMMON, 3) and valid.sum() == 3 * j - 2
        back = from_common(common, fmt, j)
        ok = valid[:, slots]
        np.testing.assert_array_equal(back[ok], joints[ok])
        assert not common[~valid].any()
        assert not valid[3].any() and not valid[0, slots[1]] and not valid[1, slots[2]]
    # OpenPose's face points share smplx's landmark slots; its body joints get their own
    coco = TO_COMMON["openpose_coco18"]
    assert COMMON_JOINTS[coco[OPENPOSE_COCO18_NAMES.index("nose")]] == "nose"
    assert COMMON_JOINTS[coco[OPENPOSE_COCO18_NAMES.index("left_hip")]] == "openpose_left_hip"
    assert COMMON_JOINTS[:24] == SMPL24_NAMES
    with pytest.raises(ValueError, match="no common-joint mapping"):
        to_common(np.zeros((1, 5, 3)), "mystery_j5")
    # hand-labelled datasets share their body-joint slots (SPIN's GT joints), apart from OpenPose's and SMPL's
    lsp, mpii, coco17 = TO_COMMON["lsp14"], TO_COMMON["mpii16"], TO_COMMON["coco17"]
    assert COMMON_JOINTS[lsp[0]] == COMMON_JOINTS[mpii[0]] == "lsp_right_ankle" == COMMON_JOINTS[coco17[16]]
    assert COMMON_JOINTS[coco17[0]] == "nose" and COMMON_JOINTS[mpii[8]] == COMMON_JOINTS[lsp[12]] == "lsp_neck"


def test_flip_tables_found_by_name_equal_the_hand_written_pairs():
    """Left / right partners come from joint names; for the formats that had hand-written tables they are the same."""
    from pmmd.augment.tables import KEYPOINT_PERMS
    from pmmd.body.keypoints import FAMILIES, family_joints, mirror_name

    def perm(n, pairs):
        p = np.arange(n)
        for a, b in pairs:
            p[a], p[b] = b, a
        return p

    smpl = ((1, 2), (4, 5), (7, 8), (10, 11), (13, 14), (16, 17), (18, 19), (20, 21), (22, 23))
    extra = ((25, 26), (27, 28), (29, 32), (30, 33), (31, 34), (35, 40), (36, 41), (37, 42), (38, 43), (39, 44))
    coco18 = ((2, 5), (3, 6), (4, 7), (8, 11), (9, 12), (10, 13), (14, 15), (16, 17))
    assert np.array_equal(KEYPOINT_PERMS["smpl24"], perm(24, smpl))
    assert np.array_equal(KEYPOINT_PERMS["agora_smpl45"], perm(45, smpl + extra))
    assert np.array_equal(KEYPOINT_PERMS["openpose_coco18"], perm(18, coco18))
    assert np.array_equal(KEYPOINT_PERMS["lsp14"], perm(14, ((0, 5), (1, 4), (2, 3), (6, 11), (7, 10), (8, 9))))
    for fam in FAMILIES:  # every left joint has its right partner, and the centre joints stay
        names = family_joints(fam)
        assert all(mirror_name(n) in names for n in names), fam


# ------------------------------------------------------------------ loaders over shards made with real SMPL
@pytest.fixture(scope="module")
def smpl_shards(shards, tmp_path_factory):
    """The sample's shards relabelled as made with "real SMPL": a model folder whose files carry no stand-in mark
    (the stand-in's arrays, so every label stays exact), and shards whose spec records that file's sha256."""
    from pmmd.body import standin
    from pmmd.body.files import read_model_file
    from pmmd.shards import merge
    from pmmd.shards.manifest import sha256_file

    from tests.helpers import shards as H

    root = tmp_path_factory.mktemp("smplshards")
    smpl = root / "smpl"
    smpl.mkdir()
    src = standin.standin_dir()
    arrays = read_model_file(src / "SMPL_NEUTRAL.pkl")
    np.savez(smpl / "SMPL_NEUTRAL.npz", **{k: np.asarray(v.toarray() if hasattr(v, "toarray") else v)
                                           for k, v in arrays.items() if k != "pmmd_standin"})
    shutil.copy2(src / "smpl_kid_template.npy", smpl / "smpl_kid_template.npy")
    ident = {"file": "SMPL_NEUTRAL.npz", "gender": "neutral", "kid_template": "smpl_kid_template.npy",
             "name": "SMPL", "sha256": sha256_file(smpl / "SMPL_NEUTRAL.npz"), "standin": False}
    out = root / "out"
    out.mkdir()
    for p in sorted(shards.glob("shard-*.h5")):
        shutil.copy2(p, out / p.name)
        with h5py.File(out / p.name, "r+") as f:
            spec = json.loads(f.attrs["spec"])
            spec["body_model"] = ident
            f.attrs["spec"] = json.dumps(spec, sort_keys=True)
        H.reseal(out / p.name)  # as if written so: the new bytes are the reference
    merge(out, progress=False)
    return out, smpl


def test_real_smpl_shards_need_the_model_at_construction(smpl_shards, monkeypatch):
    out, smpl = smpl_shards
    monkeypatch.delenv("PMMD_SMPL_DIR", raising=False)
    from pmmd.body import BodyModelError

    for cls in (Step2Dataset, Step1CropDataset):
        with pytest.raises(BodyModelError, match=r"smpl_dir=.*PMMD_SMPL_DIR"):
            cls(out)
    with pytest.raises(BodyModelError, match="does not exist"):
        Step2Dataset(out, smpl_dir=smpl / "nope")
    from pmmd.cli.augment import main as augment

    assert augment(["preview", str(out), "--n", "1", "--k", "1", "--out", str(out.parent / "p.png")]) == 2
    img, t = Step2Dataset(out, smpl_dir=smpl)[0]
    assert len(t["boxes"]) and t["depth"].max() > 0
    monkeypatch.setenv("PMMD_SMPL_DIR", str(smpl))
    assert len(Step2Dataset(out)) == len(Step2Dataset(out, smpl_dir=smpl))


def test_real_smpl_shards_refuse_another_model_file(smpl_shards, tmp_path):
    out, smpl = smpl_shards
    other = tmp_path / "other"
    shutil.copytree(smpl, other)
    with np.load(other / "SMPL_NEUTRAL.npz") as z:
        arrays = {k: z[k] for k in z.files}
    arrays["v_template"] = arrays["v_template"] + 1e-3  # a different model file
    np.savez(other / "SMPL_NEUTRAL.npz", **arrays)
    from pmmd.body import BodyModelError

    with pytest.raises(BodyModelError, match="is not the neutral model these shards were made with"):
        Step2Dataset(out, smpl_dir=other)
    with pytest.warns(UserWarning, match="used anyway"):
        d = Step2Dataset(out, smpl_dir=other, allow_other_model=True)
    assert len(d) > 0


def test_real_smpl_shards_check_the_kid_template(smpl_shards, tmp_path):
    """AGORA shards record the kid template they posed kids with: a loader refuses at construction a folder
    without it or with another one (it used to fall back to adults silently and fail in a worker)."""
    out, smpl = smpl_shards
    from pmmd.body import BodyModelError

    missing = tmp_path / "missing"
    shutil.copytree(smpl, missing)
    (missing / "smpl_kid_template.npy").unlink()
    with pytest.raises(BodyModelError, match="no smpl_kid_template.npy is beside the SMPL files"):
        Step2Dataset(out, smpl_dir=missing)
    other = tmp_path / "other_kid"
    shutil.copytree(smpl, other)
    np.save(other / "smpl_kid_template.npy", np.load(other / "smpl_kid_template.npy") + 1e-3)
    with pytest.raises(BodyModelError, match="is not the kid template these shards were made with"):
        Step1CropDataset(out, smpl_dir=other)
