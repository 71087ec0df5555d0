"""pmmd.model: losses at GT, supervision flags, gradients, translation parameterisation, true-camera predictions,
full forward + backward on Step-2 and Step-1 batches, checkpoints, ablation switches, pmmd-predict."""

from __future__ import annotations

import copy
import json
import re

import cv2
import numpy as np
import pytest
import torch

from pmmd.geometry import project
from pmmd.model import (CheckpointError, build_model, decode_translation, encode_translation, load_checkpoint,
                        save_checkpoint)
from pmmd.model import losses as L
from pmmd.model.bodies import ModelBodies
from pmmd.model.checkpoint import with_sha256
from pmmd.model.predict import letterbox, to_true_camera
from pmmd.model.rotation import axis_angle_to_matrix, matrix_to_rot6d, rot6d_to_matrix
from pmmd.model.translation import project_to_canvas

from tests.helpers.model import small_model

pytestmark = pytest.mark.usefixtures("one_thread")

PERSON_TERMS = {"has_smpl": {"loss_betas", "loss_pose", "loss_vert_local", "loss_vert_global"},
                "has_transl": {"loss_trans", "loss_vert_global"}, "has_joints2d": {"loss_j2d"},
                "has_joints3d": {"loss_j3d"}}


def train_losses(model, batch, seed=0):
    torch.manual_seed(seed)
    model.train()
    return model(*batch)


def test_translation_parameterisation_round_trips():
    g = torch.Generator().manual_seed(0)
    n, size = 200, (512, 832)
    xy = torch.rand(n, 2, generator=g, dtype=torch.float64) * 8 - 4
    z = torch.rand(n, 1, generator=g, dtype=torch.float64) * 40 + 0.5
    pelvis = torch.cat([xy, z], 1)
    c = torch.rand(n, 2, generator=g, dtype=torch.float64) * 1200 - 200
    wh = torch.rand(n, 2, generator=g, dtype=torch.float64) * 600 + 2
    boxes = torch.cat([c - wh / 2, c + wh / 2], 1)
    for margin in (0.0, 0.2):
        t = encode_translation(pelvis, boxes, size, 1000.0, margin)
        back = decode_translation(t, boxes, size, 1000.0, margin)
        assert (back - pelvis).abs().max() < 1e-6
        assert (encode_translation(back, boxes, size, 1000.0, margin) - t).abs().max() < 1e-6
    # the pelvis pixel is the RoI centre + side * (du, dv); d is log(Z side / f0)
    t = encode_translation(pelvis, boxes, size)
    side = (boxes[:, 2:] - boxes[:, :2]).max(1).values
    u = 1000 * pelvis[:, 0] / pelvis[:, 2] + 416
    assert torch.allclose(u, (boxes[:, 0] + boxes[:, 2]) / 2 + side * t[:, 0])
    assert torch.allclose(t[:, 2].exp(), pelvis[:, 2] * side / 1000)


def test_rot6d_round_trip():
    R = axis_angle_to_matrix(torch.randn(50, 3, dtype=torch.float64) * 2)
    assert torch.allclose(rot6d_to_matrix(matrix_to_rot6d(R)), R, atol=1e-12)
    R2 = rot6d_to_matrix(torch.randn(50, 6, dtype=torch.float64))
    assert torch.allclose(R2 @ R2.transpose(1, 2), torch.eye(3, dtype=torch.float64).expand(50, 3, 3), atol=1e-12)
    assert torch.allclose(torch.det(R2), torch.ones(50, dtype=torch.float64))


def test_every_loss_zero_at_gt_and_positive_perturbed(step2_batch):
    t = step2_batch[1][0]
    gt = ModelBodies({"standin": True}).ground_truth(t, torch.device("cpu"))
    p = len(t["boxes"])
    flag = torch.ones(p, dtype=torch.bool)
    boxes = t["boxes"].float()
    j2d = t["joints2d"].float()
    j3d = t["joints3d"].float()
    pel = t["pelvis_canonical"].float()
    soft = torch.rand(p, 14, 14, generator=torch.Generator().manual_seed(0)) * 0.9 + 0.05
    def bump(x, d):  # a non-uniform perturbation (a uniform shift is invisible to root-centred terms)
        return x + d * torch.linspace(0.5, 1.5, x.numel()).reshape(x.shape)

    cases = {
        "betas": lambda d: L.loss_betas(bump(t["betas"][:, :10].float(), d), t["betas"].float(), flag),
        "pose": lambda d: L.loss_pose(bump(gt["rotmat"], d), gt["rotmat"], flag),
        "j3d": lambda d: L.loss_j3d(bump(j3d, d), j3d, flag),
        "j2d": lambda d: L.loss_j2d(bump(j2d[..., :2], d), j2d, boxes, flag),
        "trans": lambda d: L.loss_trans(bump(pel, d), pel, flag),
        "vert_local": lambda d: L.loss_vert_local(bump(gt["vertices"], d), gt["vertices"], flag),
        "vert_global": lambda d: L.loss_vert_global(gt["vertices"], bump(pel, d), gt["vertices"], pel, flag),
        "mask": lambda d: L.loss_mask(bump(torch.logit(soft)[:, None], d), soft),
    }
    for name, f in cases.items():
        assert float(f(0.0)) == pytest.approx(0.0, abs=1e-6), name
        assert float(f(0.01)) > 1e-7, name
    # rows without their flag contribute nothing, NaN included
    none = torch.zeros(p, dtype=torch.bool)
    nan = torch.full_like(pel, float("nan"))
    assert float(L.loss_trans(nan, pel, none)) == 0.0


def test_supervision_flags_remove_exactly_their_terms(model, step1_batch):
    base = {k: float(v.detach()) for k, v in train_losses(model, step1_batch).items()}
    assert all(v > 0 for k, v in base.items() if k not in ("loss_rpn_box", "loss_box_reg")), base
    for flag, terms in PERSON_TERMS.items():
        images, targets = step1_batch
        targets = [dict(t, **{flag: torch.zeros_like(t[flag])}) for t in targets]
        got = {k: float(v.detach()) for k, v in train_losses(model, (images, targets)).items()}
        assert got.keys() == base.keys()
        for k in base:
            if k in terms:
                assert got[k] == 0.0, (flag, k)
            else:
                assert got[k] == pytest.approx(base[k], rel=1e-4, abs=1e-7), (flag, k)


def test_step2_forward_backward_reaches_every_head(step2_batch, step1_batch):
    model = small_model(discriminator={"enabled": True})
    losses = train_losses(model, step2_batch)
    assert {"loss_depth", "loss_vert_global", "loss_mask", "loss_adv", "loss_disc"} <= set(losses)
    assert all(v.ndim == 0 and torch.isfinite(v) for v in losses.values())
    sum(losses.values()).backward()
    for name, child in model.named_children():
        params = list(child.parameters())
        for pname, prm in child.named_parameters():
            assert prm.grad is not None and prm.grad.abs().sum() > 0, f"{name}.{pname} got no gradient"
        assert params or name in ("normalize", "smpl_pooler", "trans_pooler"), name
    # the generator's adversarial term must not train the critic (and vice versa)
    model.zero_grad()
    losses = train_losses(model, step1_batch)
    losses["loss_adv"].backward(retain_graph=True)
    assert all(p.grad is None or p.grad.abs().sum() == 0 for p in model.discriminator.parameters())
    model.zero_grad()
    losses["loss_disc"].backward()
    assert all(p.grad is None or p.grad.abs().sum() == 0 for p in model.smpl_head.parameters())
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in model.discriminator.parameters())


def test_eval_outputs_canvas_and_canonical(model, step2_batch):
    model.eval()
    out = model(*step2_batch)
    assert len(out) == 2
    for o in out:
        k = len(o["boxes"])
        assert o["pelvis"].shape == (k, 3) and o["body_pose"].shape == (k, 69) and o["betas"].shape == (k, 10)
        assert (o["pelvis"][:, 2] > 0).all()
        assert o["depth"].shape == (128, 208)


def test_true_camera_predictions_reproject_on_the_same_pixels():
    rng = np.random.default_rng(0)
    canvas = (512, 832)
    for h, w, f, cx, cy in [(720, 1280, 995.6, 640.0, 360.0), (1920, 1080, 1962.0, 530.0, 980.0),
                            (300, 500, 400.0, 240.0, 160.0)]:
        K = np.array([[f, 0, cx], [0, f * 1.01, cy], [0, 0, 1.0]])
        lb = letterbox(np.zeros((h, w, 3), np.uint8), K, canvas)
        pel_can = np.stack([rng.uniform(-3, 3, 6), rng.uniform(-2, 2, 6), rng.uniform(2, 30, 6)], 1)
        box_can = np.stack([rng.uniform(0, 400, 6), rng.uniform(0, 200, 6)], 1)
        box_can = np.concatenate([box_can, box_can + 100], 1)
        pred = {"pelvis": pel_can, "boxes": box_can, "scores": np.ones(6), "global_orient": np.zeros((6, 3)),
                "body_pose": np.zeros((6, 69)), "betas": np.zeros((6, 10))}
        persons = to_true_camera(pred, lb, canvas, 1000.0, np.zeros((6, 3)))
        K_can = np.array([[1000.0, 0, canvas[1] / 2], [0, 1000.0, canvas[0] / 2], [0, 0, 1]])
        uv_canvas = project(pel_can, K_can)
        (sx, sy), (left, top) = lb["scale"], lb["offset"]
        expect = np.stack([(uv_canvas[:, 0] - left) / sx, (uv_canvas[:, 1] - top) / sy], 1)
        got = project(np.stack([p["pelvis"] for p in persons]), K)
        assert np.abs(got - expect).max() < 1e-6
        # depth follows the focal: Z_true = Z_canonical * f_canvas / f0
        fc = (lb["K"][0, 0] + lb["K"][1, 1]) / 2
        assert np.allclose([p["pelvis"][2] for p in persons], pel_can[:, 2] * fc / 1000.0)
        # boxes back in original pixels
        b = np.stack([p["bbox"] for p in persons])
        assert np.allclose(b[:, 0] * sx + left, box_can[:, 0])


def test_predict_api(model, agora_sample):
    from pmmd.shards import ShardDataset

    rec = ShardDataset(agora_sample)[0]
    persons = model.predict([rec["image"]], [rec["K"]], vertices=True, score_thresh=0.0)[0]
    assert persons, "an untrained model still returns boxes at score threshold 0"
    p = persons[0]
    assert {"bbox", "score", "global_orient", "body_pose", "betas", "transl", "pelvis", "vertices"} <= set(p)
    assert p["vertices"].shape == (6890, 3) and p["betas"].shape == (10,)
    rest = model.bodies.neutral(torch.device("cpu")).rest_pelvis(torch.from_numpy(p["betas"]).float())
    assert np.allclose(p["pelvis"] - p["transl"], rest[0].numpy(), atol=1e-5)
    with pytest.raises(ValueError, match="uint8"):
        model.predict([rec["image"].astype(np.float32)], [rec["K"]])
    thresh = model.roi_heads.score_thresh
    model.roi_heads.score_thresh = 1.1  # no detection at all: empty, well-formed results
    try:
        assert model.predict([rec["image"]], [rec["K"]], vertices=True) == [[]]
        model.eval()
        canvas = letterbox(rec["image"], rec["K"], (512, 832))["image"]
        (o,) = model(torch.from_numpy(canvas).permute(2, 0, 1)[None])
        assert o["boxes"].shape == (0, 4) and o["body_pose"].shape == (0, 69)
    finally:
        model.roi_heads.score_thresh = thresh


def test_checkpoint_round_trip(model, step1_batch, tmp_path):
    path = save_checkpoint(tmp_path / "m.pt", model, epoch=3)
    assert not list(tmp_path.glob("*.tmp"))
    again = load_checkpoint(path)
    assert not again.training and torch.load(path, weights_only=True)["epoch"] == 3
    model.eval()
    a, b = model(step1_batch[0]), again(step1_batch[0])
    for x, y in zip(a, b):
        for k in ("boxes", "scores", "pelvis", "betas"):
            assert torch.equal(x[k], y[k]), k
    foreign = torch.load(path, weights_only=True)
    foreign["config"]["smpl_head"]["layers"] = 3
    torch.save(with_sha256(foreign), tmp_path / "foreign.pt")
    with pytest.raises(CheckpointError, match="foreign.pt: unknown model config key 'smpl_head.layers'"):
        load_checkpoint(tmp_path / "foreign.pt")
    (tmp_path / "bad.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="bad.pt"):
        load_checkpoint(tmp_path / "bad.pt")
    with pytest.raises(CheckpointError, match="no such"):
        load_checkpoint(tmp_path / "missing.pt")


def test_ablation_switches(step1_batch):
    off = {k: False for k in ("cp_roi_align", "dense_attention", "global_vertex_loss", "global_translation_feature",
                              "local_translation_feature")}
    model = small_model(ablation=off)
    assert model.smpl_pooler.plain and not model.smpl_head.dense_attention
    assert model.trans_head.conv is None and not model.trans_head.use_local
    assert model.smpl_head.convs[0][0].in_channels == model.backbone.out_channels
    losses = train_losses(model, step1_batch)
    assert "loss_vert_global" not in losses and "loss_trans" in losses
    sum(losses.values()).backward()
    full = small_model()
    assert full.smpl_head.convs[0][0].in_channels == full.backbone.out_channels + 1


def test_step1_recipe_weights_zero_drop_terms(step1_batch):
    model = small_model(losses={"depth": 0.0, "trans": 0.0, "vert_global": 0.0})
    losses = train_losses(model, step1_batch)
    assert not {"loss_depth", "loss_trans", "loss_vert_global"} & set(losses)
    assert {"loss_j2d", "loss_vert_local", "loss_mask"} <= set(losses)
    sum(losses.values()).backward()  # the full model's forward + backward on a Step-1 crop batch
    assert model.smpl_head.fc1.weight.grad.abs().sum() > 0 and model.trans_head.mlp[0].weight.grad.abs().sum() > 0
    assert all(torch.isfinite(p.grad).all() for p in model.parameters() if p.grad is not None)


def test_pmmd_predict_cli(model, agora_sample, tmp_path, capsys):
    from pmmd.cli.predict import main
    from pmmd.predictions import read_prediction_file
    from pmmd.shards import ShardDataset

    rec = ShardDataset(agora_sample)[0]
    src = tmp_path / "imgs" / "sub"
    src.mkdir(parents=True)
    cv2.imwrite(str(src / "a.png"), cv2.resize(rec["image"], (320, 180))[..., ::-1])
    ckpt = save_checkpoint(tmp_path / "m.pt", model)
    out = tmp_path / "out"
    assert main([str(tmp_path / "imgs"), "--checkpoint", str(ckpt), "--focal", "250", "--out", str(out),
                 "--score-thresh", "0"]) == 0
    doc = read_prediction_file(out / "sub__a.json")
    assert doc["source"] == "sub/a.png" and doc["image_size"] == [180, 320] and doc["K"][0, 0] == 250
    assert doc["persons"] and len(doc["persons"][0]["betas"]) == 10
    png = cv2.imread(str(out / "sub__a.png"))
    assert png.shape[0] == 180 and png.shape[1] > 320
    # bad input: one line on stderr, no traceback, non-zero exit
    capsys.readouterr()
    for argv in ([str(tmp_path / "nothing"), "--checkpoint", str(ckpt), "--out", str(out)],
                 [str(tmp_path / "imgs"), "--checkpoint", str(tmp_path / "nope.pt"), "--out", str(out)],
                 [str(tmp_path / "imgs"), "--checkpoint", str(ckpt), "--focal", "-3", "--out", str(out)]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.startswith("pmmd-predict: ") and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    (tmp_path / "imgs" / "broken.jpg").write_bytes(b"xx")
    assert main([str(tmp_path / "imgs"), "--checkpoint", str(ckpt), "--out", str(out), "--no-render"]) == 1
    assert "broken.jpg: cannot decode" in capsys.readouterr().err
    assert json.loads((out / "sub__a.json").read_text())["format"] == "pmmd-predictions"


def test_config_base_merge():
    from pmmd.model import load_model_config

    small, full = load_model_config("model_small"), load_model_config("model_pmmd")
    assert small["backbone"]["name"] == "resnet18" and small["backbone"]["norm"] == full["backbone"]["norm"]
    assert small["losses"] == full["losses"] and "base" not in small
    cfg = copy.deepcopy(small)
    resolved = {**small["backbone"], "norm": "batchnorm", "trainable_layers": 5}  # the automatic keys made explicit
    assert build_model(cfg).config == {**small, "backbone": resolved}


def test_config_is_the_schema_with_the_user_keys_and_refuses_unknown_keys(tmp_path):
    from pmmd.model import ModelConfigError, load_model_config

    full = load_model_config("model_pmmd")
    cfg = load_model_config({"rpn": {"nms_thresh": 0.6}, "losses": {"depth": 0.0}})
    assert cfg["rpn"]["nms_thresh"] == 0.6 and cfg["losses"]["depth"] == 0.0
    assert cfg["rpn"]["fg_iou"] == full["rpn"]["fg_iou"] and cfg["backbone"] == full["backbone"]
    assert load_model_config({}) == full and load_model_config({"base": "model_small"}) == \
        load_model_config("model_small")
    for bad, message in [({"backbone": {"nmae": "resnet18"}}, "'backbone.nmae' (nearest known: backbone.name"),
                         ({"discriminator": {"args": {"hiden": 8}}}, "'discriminator.args.hiden' (nearest known: "
                                                                    "discriminator.args.hidden"),
                         ({"smpl_heda": {}}, "'smpl_heda' (nearest known: smpl_head"),
                         ({"rpn": 3}, "'rpn' must be a mapping"),
                         ({"canonical_focal": {"x": 1}}, "'canonical_focal' takes a value, not a mapping")]:
        with pytest.raises(ModelConfigError, match=re.escape(message)):
            load_model_config(bad)
        with pytest.raises(ModelConfigError):
            build_model({"base": "model_small", **bad})
    path = tmp_path / "m.yaml"
    path.write_text("base: model_small\nbox_head: {score_thres: 0.1}\n")
    with pytest.raises(ModelConfigError, match="'box_head.score_thres' .*box_head.score_thresh"):
        load_model_config(path)


def test_valid_box_is_the_image_rectangle_on_the_canvas(agora_sample):
    from pmmd.data import Step2Dataset, to_target
    from pmmd.shards import ShardDataset

    d = Step2Dataset(agora_sample, seed=4)
    stored = ShardDataset(agora_sample)
    for i in range(3):
        rec = d.record(i)
        h, w = (int(v) for v in stored[i]["image_size"])
        A = rec["augment"]["A"]
        corners = np.array([[0, 0, 1], [w, h, 1]], float) @ A.T
        exact = np.clip(np.concatenate([corners[:, :2].min(0), corners[:, :2].max(0)]), 0, [832, 512, 832, 512])
        vb = to_target(rec)[1]["valid_box"].numpy()
        assert np.abs(vb - exact).max() <= 1.0, (vb, exact)  # pixel centres decide the mask: within a pixel


@pytest.mark.parametrize("which", ["step2", "step1"])
def test_j2d_projection_is_the_canvas_camera_exact_at_gt(model, which, step2_batch, step1_batch):
    """The 2D-joint loss projects GT-placed joints onto the GT pixels for any focal (Step-1 crops are far from
    f0 = 1000): pelvis-centred GT joints at the GT canonical pelvis, through ``_project`` with the canvas K, equal
    the GT joints projected with K directly."""
    images, targets = step2_batch if which == "step2" else step1_batch
    h, w = images.shape[-2:]
    worst = 0.0
    for t in targets:
        has = t["has_smpl"].bool()
        if not has.any():
            continue
        body = model.bodies.ground_truth(t, torch.device("cpu"))
        joints = body["joints"][has].double()
        pel_c = t["pelvis_canonical"][has].double()
        K = t["K"].double().expand(len(joints), 3, 3)
        uv = project_to_canvas(joints, pel_c, K, (h, w), model.f0)
        direct = project((joints + t["pelvis"][has].double()[:, None]).numpy(), t["K"].numpy())
        worst = max(worst, float(np.abs(uv.numpy() - direct).max()))
    f = float(targets[0]["K"][0, 0])
    assert worst < 2e-3, (which, f, worst)


def test_joint_losses_read_the_common_layout_whatever_the_format():
    """Each dataset joint reaches the loss through its common slot and is compared with the model joint named for
    that slot (by name, not by the format's joint count); invalid slots carry no weight."""
    from pmmd.data.joints import OPENPOSE_COCO18_NAMES, SMPL24_NAMES, SMPLX_LANDMARK_NAMES, to_common
    from pmmd.model.joints import TRAINED_SLOTS, common_targets, predicted_common

    model_names = SMPL24_NAMES + SMPLX_LANDMARK_NAMES
    rng = np.random.default_rng(0)
    j2 = np.concatenate([rng.uniform(0, 100, (2, 18, 2)), np.ones((2, 18, 1))], -1).astype(np.float32)
    j2[1, 3, 2] = 0  # an undetected joint
    c2, v2 = to_common(j2, "openpose_coco18", confidence=True, present=np.ones(2, bool))
    c3, v3 = to_common(np.zeros((2, 0, 3), np.float32), "openpose_coco18")
    t = {"joints2d_common": torch.from_numpy(c2), "joints2d_common_valid": torch.from_numpy(v2),
         "joints3d_common": torch.from_numpy(np.zeros_like(c2)), "joints3d_common_valid": torch.from_numpy(v3)}
    g2, g3 = common_targets(t, torch.device("cpu"))
    assert torch.isnan(g3).all()  # no 3D joints in this format: nothing to compare
    model = torch.zeros(1, 45, 3)
    model[0, :, 0] = torch.arange(45.0)  # each model joint carries its own index
    which = predicted_common(model)[0, :, 0].long().tolist()
    slots = TRAINED_SLOTS.tolist()
    for k, name in enumerate(OPENPOSE_COCO18_NAMES):
        col = [i for i, s in enumerate(slots) if torch.equal(g2[0, i, :2], torch.from_numpy(j2[0, k, :2]))]
        assert len(col) == 1, name
        predicted_by = model_names[which[col[0]]]
        assert predicted_by == name, (name, predicted_by)  # OpenPose's hip by SMPL's hip, its nose by the landmark
        assert float(g2[1, col[0], 2]) == (0.0 if k == 3 else 1.0)
    assert float(g2[0].sum(0)[2]) == 18.0  # only the format's 18 joints carry confidence


def test_pmmd_predict_on_shards_is_scored_by_pmmd_eval(model, agora_sample, tmp_path, capsys):
    """--data SHARDS predicts with each image's stored K and source, so pmmd-eval matches every file."""
    from pmmd.cli.eval import main as eval_main
    from pmmd.cli.predict import main
    from pmmd.predictions import file_name, read_prediction_file
    from pmmd.shards import ShardDataset

    ckpt = save_checkpoint(tmp_path / "m.pt", model)
    out = tmp_path / "pred"
    assert main(["--data", str(agora_sample), "--checkpoint", str(ckpt), "--out", str(out), "--score-thresh", "0",
                 "--no-render"]) == 0
    ds = ShardDataset(agora_sample, maps=False)
    for i in range(len(ds)):
        rec = ds[i]
        doc = read_prediction_file(out / file_name(rec["source"]))
        assert doc["source"] == rec["source"] and doc["dataset"] == "agora"
        assert np.array_equal(doc["K"], rec["K"]) and doc["image_size"] == list(rec["image_size"])
    res = tmp_path / "eval"
    assert eval_main(["--data", str(agora_sample), "--predictions", str(out), "--out", str(res), "--no-progress",
                      "--no-plots"]) == 0
    info = json.loads((res / "metrics.json").read_text())["methods"][0]["info"]
    assert info.get("images_without_predictions", 0) == 0 and info["predicted_persons"] > 0
    capsys.readouterr()
    for argv in (["--checkpoint", str(ckpt), "--out", str(out)],  # neither input
                 [str(tmp_path), "--data", str(agora_sample), "--checkpoint", str(ckpt), "--out", str(out)],
                 ["--data", str(agora_sample), "--focal", "500", "--checkpoint", str(ckpt), "--out", str(out)]):
        with pytest.raises(SystemExit) as e:
            main(argv)
        assert e.value.code == 2
    assert main(["--data", str(tmp_path / "none"), "--checkpoint", str(ckpt), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "pmmd-predict:" in err and "Traceback" not in err
    # a stand-in checkpoint's parameters are for the stand-in body: real SMPL files would mesh them wrongly
    assert main(["--data", str(agora_sample), "--checkpoint", str(ckpt), "--out", str(out), "--smpl-dir",
                 str(tmp_path)]) == 2
    assert "stand-in body model" in capsys.readouterr().err


def test_joint_losses_equal_the_former_per_format_layout_for_agora_and_3dpw():
    """The common-layout losses give the values the former 45-joint model layout gave (mapping by joint count):
    2D mean over 45 joints, 3D centred on SMPL's pelvis, for AGORA's smpl45 and 3DPW's coco18 / smpl24 formats;
    formats without SMPL's pelvis are centred on their own pelvis or hips instead of counting nothing."""
    from pmmd.data.joints import to_common
    from pmmd.model.joints import NUM_MODEL_JOINTS, ROOT_GROUPS, common_targets, predicted_common

    coco18_to_model = (24, 12, 17, 19, 21, 16, 18, 20, 2, 5, 8, 1, 4, 7, 25, 26, 27, 28)  # the former table
    g = torch.Generator().manual_seed(0)
    model = torch.rand(3, 45, 3, generator=g) * 100
    boxes = torch.tensor([[10.0, 5.0, 90.0, 95.0]]).expand(3, 4)
    flag = torch.ones(3, dtype=torch.bool)

    def target(fmt2, j2, fmt3, j3):
        c2, v2 = to_common(j2.numpy(), fmt2, confidence=True, present=np.ones(3, bool))
        c3, v3 = to_common(j3.numpy(), fmt3, present=np.ones(3, bool))
        return common_targets({"joints2d_common": torch.from_numpy(c2), "joints2d_common_valid": torch.from_numpy(v2),
                               "joints3d_common": torch.from_numpy(c3), "joints3d_common_valid": torch.from_numpy(v3)},
                              torch.device("cpu"))

    def old_layout(points, index, fill):
        out = torch.full((3, 45, points.shape[-1]), fill)
        out[:, list(index)] = points
        return out

    for fmt2, n2, idx2, fmt3, n3 in (("agora_smpl45", 45, range(45), "agora_smpl45", 45),
                                     ("openpose_coco18", 18, coco18_to_model, "smpl24_jointpositions", 24)):
        j2 = torch.cat([torch.rand(3, n2, 2, generator=g) * 100, torch.rand(3, n2, 1, generator=g)], -1)
        j3 = torch.rand(3, n3, 3, generator=g)
        g2, g3 = target(fmt2, j2, fmt3, j3)
        new2 = L.loss_j2d(predicted_common(model)[..., :2], g2, boxes, flag, NUM_MODEL_JOINTS)
        old2 = L.loss_j2d(model[..., :2], old_layout(j2, idx2, 0.0), boxes, flag)
        assert torch.allclose(new2, old2, rtol=1e-6), (fmt2, new2, old2)
        new3 = L.loss_j3d(predicted_common(model), g3, flag, ROOT_GROUPS)
        old3 = L.loss_j3d(model, old_layout(j3, range(n3), float("nan")), flag)
        assert torch.allclose(new3, old3, rtol=1e-6), (fmt3, new3, old3)
    # a 3D format without SMPL's pelvis (Human3.6M's 17 mocap joints) is centred on its own pelvis, not dropped
    _, g3 = target("agora_smpl45", torch.zeros(3, 0, 3), "h36m17_d3_mono", torch.rand(3, 17, 3, generator=g))
    assert float(L.loss_j3d(predicted_common(model), g3, flag, ROOT_GROUPS)) > 0


def test_zero_proposals_give_empty_detections_of_every_key():
    """NaN weights (a diverged run) leave no proposal: every output is empty, with its shape, and nothing raises."""
    m = small_model().eval()
    with torch.no_grad():
        for p in m.parameters():
            p.fill_(float("nan"))
        out = m(torch.zeros(2, 3, 256, 256, dtype=torch.uint8))
    assert len(out) == 2
    for o in out:
        assert o["boxes"].shape == (0, 4) and o["scores"].shape == (0,) and o["rotmat"].shape == (0, 24, 3, 3)
        assert o["pelvis"].shape == (0, 3) and o["betas"].shape == (0, 10) and o["mask"].shape[0] == 0
