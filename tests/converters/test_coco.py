"""pmmd-prepare coco on the built-in COCO / EFT / CLIFF-format sample (stand-in bodies): every annotation accounted
for, CLIFF's camera convention, EFT's crop-to-full translation, the self-check catching wrong conventions, the
pseudo-GT matching, bad inputs, and the loaders on the result. References come from the raw files (json / np.load),
not from the converter's reader."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from pmmd.body import standin_body_model, standin_dir
from pmmd.converters.coco import command as coco
from pmmd.converters import pseudo_gt as G
from pmmd.converters.coco.sample import GHOST_ANNOT_ID, write_sample
from pmmd.record import BOX_SOURCES, INSTANCE_UNLABELLED, PSEUDO_GT
from pmmd.shards import ShardDataset, read_ledger, read_manifest

SMPL45_TO_COCO17 = [24, 26, 25, 28, 27, 16, 17, 18, 19, 20, 21, 1, 2, 4, 5, 7, 8]  # written out independently


def convert(paths: dict, out: Path, *argv: str, eft=None, cliff=None) -> tuple[int, dict | None]:
    """pmmd-prepare coco as a user runs it (exit status and one-line errors from pmmd.cli.prepare)."""
    from pmmd.cli.prepare import main as prepare

    root = paths["coco"].parent.parent
    coco.prepare.cache_clear()
    rc = prepare(["coco", "--root", str(root), "--split", "train2014", "--out", str(out), "--no-progress",
                  "--eft", str(eft or paths["eft"]), "--cliff", str(cliff or paths["cliff"]), *argv,
                  "--smpl-dir", str(standin_dir())])
    return rc, (read_manifest(out) if rc == 0 and (out / "manifest.json").exists() else None)


def records(out: Path) -> dict[str, dict]:
    ds = ShardDataset(str(out))
    return {ds[i]["source"]: ds[i] for i in range(len(ds))}


@pytest.fixture(scope="session")
def sample(tmp_path_factory) -> dict:
    return write_sample(tmp_path_factory.mktemp("coco") / "data")


@pytest.fixture(scope="session")
def converted(sample, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("coco_out")
    assert convert(sample, out)[0] == 0
    return out


def raw(sample):
    doc = json.loads(sample["coco"].read_text())
    cliff = dict(np.load(sample["cliff"]))
    eft = json.loads(sample["eft"].read_text())
    return doc, cliff, eft


def test_sample_files_are_in_the_release_formats(sample):
    doc, cliff, eft = raw(sample)
    assert {"images", "annotations", "categories"} <= set(doc) and doc["categories"][0]["name"] == "person"
    a = doc["annotations"][0]
    assert {"id", "image_id", "bbox", "keypoints", "num_keypoints", "iscrowd", "area", "segmentation"} <= set(a)
    assert len(a["keypoints"]) == 51 and all(isinstance(v, int) for v in a["keypoints"])
    assert sorted(cliff) == sorted(G.CLIFF_KEYS)
    n = len(cliff["imgname"])
    assert cliff["pose"].shape == (n, 72) and cliff["part"].shape == (n, 24, 3) and cliff["S"].shape == (n, 24, 4)
    assert str(cliff["imgname"][0]).startswith("train2014/COCO_train2014_")
    assert set(eft) == {"ver", "data"}
    e = eft["data"][0]
    assert np.asarray(e["parm_pose"]).shape == (24, 3, 3) and len(e["parm_cam"]) == 3 and "annotId" in e
    assert e["imageName"].startswith("COCO_train2014_") and "/" not in e["imageName"]


def test_every_annotation_is_a_meshed_2d_only_or_ignore_person_and_counts_reconcile(sample, converted):
    doc, _, _ = raw(sample)
    m = read_manifest(converted)
    recs = records(converted)
    ledger = read_ledger(converted / "rejects.jsonl")
    by_image = {}
    for a in doc["annotations"]:
        by_image.setdefault(a["image_id"], []).append(a)
    names = {im["id"]: f"train2014/{im['file_name']}" for im in doc["images"]}
    t = m["totals"]
    assert t["images_seen"] == t["images_written"] == len(by_image) == 2
    assert t["persons_seen"] == len(doc["annotations"]) == 6
    assert m["options"]["pseudo_gt"]["json"]["images_without_persons"] == len(doc["images"]) - len(by_image) == 1
    for iid, anns in by_image.items():
        r = recs[names[iid]]
        rejected = {x["person_id"] for x in ledger if x["source"] == names[iid]}
        assert set(r["person_id"].tolist()) | rejected == {a["id"] for a in anns}
        assert not set(r["person_id"].tolist()) & rejected
        ignore = {tuple(np.round(b, 2)) for b in r["ignore_boxes"].tolist()}
        want = {tuple(np.round([a["bbox"][0], a["bbox"][1], a["bbox"][0] + a["bbox"][2], a["bbox"][1] + a["bbox"][3]],
                               2)) for a in anns if a["id"] in rejected}
        assert ignore == want
    assert {x["reason"] for x in ledger} == {"crowd", "few_keypoints"}


def test_cliff_and_eft_meshes_land_on_cocos_keypoints(sample, converted):
    doc, cliff, _ = raw(sample)
    recs = records(converted)
    anns = {a["id"]: a for a in doc["annotations"]}
    model = standin_body_model("neutral")
    seen = set()
    for _src, r in recs.items():
        h, w = r["image_size"].tolist()
        K = np.array([[np.hypot(w, h), 0, w // 2], [0, np.hypot(w, h), h // 2], [0, 0, 1]])  # CLIFF's renderer
        assert np.allclose(r["K"], K)
        for k, pid in enumerate(r["person_id"].tolist()):
            kp = np.asarray(anns[pid]["keypoints"], float).reshape(17, 3)
            lab = kp[:, 2] > 0
            if not r["has_smpl"][k]:
                assert r["box_source"][k] == BOX_SOURCES.index("annotation") and r["pseudo_gt"][k] == 0
                x, y, bw, bh = anns[pid]["bbox"]
                assert np.allclose(r["bbox_body"][k], [x, y, x + bw, y + bh], atol=1e-4)
                assert np.allclose(r["joints2d"][k][lab, :2], kp[lab, :2] + 0.5)
                seen.add("2d")
                continue
            with torch.no_grad():
                j = model(r["betas"][k:k + 1], r["global_orient"][k:k + 1], r["body_pose"][k:k + 1],
                          r["transl"][k:k + 1])["joints"][0].double().numpy()[SMPL45_TO_COCO17]
            uv = (j @ K.T)[:, :2] / j[:, 2:]
            err = np.linalg.norm(uv[lab] - (kp[lab, :2] + 0.5), axis=1)
            assert err.mean() < 1.6, (pid, err)  # the sample's 0.7 px noise plus integer storage
            assert abs(r["reproj_error"][k] - err.mean()) < 0.05
            source = PSEUDO_GT[r["pseudo_gt"][k]]
            if source == "cliff":
                row = int(np.flatnonzero(cliff["annot_id"] == pid)[0])
                assert np.array_equal(r["transl"][k], cliff["global_t"][row].astype(np.float32))  # global_t = transl
                assert r["has_transl"][k]
            else:
                assert source == "eft" and not r["has_transl"][k]
            seen.add(source)
            assert r["box_source"][k] == BOX_SOURCES.index("mesh")
        inst = r["instance"]
        for k in np.flatnonzero(~r["has_smpl"]):  # 2D-only persons: their box is "present, not a target"
            x0, y0, x1, y1 = np.round(r["bbox_body"][k]).astype(int)
            win = inst[y0 + 1:y1 - 1, x0 + 1:x1 - 1]
            assert np.all((win == INSTANCE_UNLABELLED) | (win > 0)) and (win == INSTANCE_UNLABELLED).any()
    assert seen == {"cliff", "eft", "2d"}


def test_pseudo_gt_matching_is_counted_in_the_manifest(converted):
    files = {f["source"]: f for f in read_manifest(converted)["options"]["pseudo_gt"]["files"]}
    assert files["cliff"]["unmatched"] == {"no_such_annotation": 1}
    assert str(GHOST_ANNOT_ID) in files["cliff"]["unmatched_examples"]["no_such_annotation"][0]
    assert files["cliff"]["used"] == 2 and files["cliff"]["matched_by_annot_id"] == 2
    assert files["eft"]["matched"] == 2 and files["eft"]["superseded"] == 1 and files["eft"]["used"] == 1


def test_eft_without_annot_ids_is_matched_by_nearest_centre(sample, converted, tmp_path):
    eft = json.loads(sample["eft"].read_text())
    for e in eft["data"]:
        del e["annotId"]
    p = tmp_path / "eft_no_ids.json"
    p.write_text(json.dumps(eft))
    rc, m = convert(sample, tmp_path / "out", eft=p)
    assert rc == 0
    f = next(f for f in m["options"]["pseudo_gt"]["files"] if f["source"] == "eft")
    assert f["matched_by_centre"] == 2 and f["unmatched"] == {}
    a, b = records(converted), records(tmp_path / "out")
    for src in a:
        assert np.array_equal(a[src]["person_id"], b[src]["person_id"])
        assert np.array_equal(a[src]["transl"], b[src]["transl"])


@pytest.mark.parametrize("pp", ["swapped", "origin"])
def test_a_wrong_principal_point_is_caught_by_the_self_check(sample, tmp_path, monkeypatch, pp):
    wrong = {"swapped": lambda w, h: (h // 2, w // 2), "origin": lambda w, h: (0, 0)}[pp]
    monkeypatch.setattr(G, "principal_point", wrong)
    rc, m = convert(sample, tmp_path / "out")
    assert rc == 0
    reasons = [r["reason"] for r in read_ledger(tmp_path / "out" / "rejects.jsonl")]
    assert reasons.count("reprojection") >= 2  # the CLIFF persons (both images are not square)


def test_global_t_treated_as_the_pelvis_is_caught_by_the_self_check(sample, tmp_path, monkeypatch):
    from pmmd.converters import wild

    original = wild.fit_bodies
    model = standin_body_model("neutral")

    def pelvis_mistake(*a, **kw):
        b = original(*a, **kw)
        cl = b.pseudo_gt == PSEUDO_GT.index("cliff")
        b.transl[cl] = b.transl[cl] - model.rest_pelvis(b.betas[cl]).double().numpy()  # transl = global_t - J0
        return b

    monkeypatch.setattr(wild, "fit_bodies", pelvis_mistake)
    rc, m = convert(sample, tmp_path / "out")
    assert rc == 0
    bad = [r for r in read_ledger(tmp_path / "out" / "rejects.jsonl") if r["reason"] == "reprojection"]
    assert len(bad) >= 1 and all(r["person_id"] in (101, 201) for r in bad)


def test_nan_parameters_fall_back_and_are_counted(sample, tmp_path):
    z = dict(np.load(sample["cliff"]))
    z["pose"][0, 5] = np.nan  # annotation 101's CLIFF fit
    p = tmp_path / "cliff.npz"
    np.savez(p, **z)
    rc, m = convert(sample, tmp_path / "out", cliff=p)
    assert rc == 0
    f = next(f for f in m["options"]["pseudo_gt"]["files"] if f["source"] == "cliff")
    assert f["unmatched"] == {"nan_params": 1, "no_such_annotation": 1}
    r = next(r for r in records(tmp_path / "out").values() if 101 in r["person_id"])
    k = r["person_id"].tolist().index(101)
    assert not r["has_smpl"][k] and np.isfinite(r["global_orient"]).all()  # 2D only, nothing NaN stored


def test_bad_inputs_are_one_line_errors_or_rejects(sample, tmp_path, capsys):
    root = tmp_path / "bad"
    paths = write_sample(root)
    (root / "train2014" / "COCO_train2014_000000000049.jpg").unlink()
    rc, m = convert(paths, tmp_path / "out1")
    assert rc == 0
    rej = [r for r in read_ledger(tmp_path / "out1" / "rejects.jsonl") if r["person_id"] is None]
    assert [(r["reason"], r["num_persons"]) for r in rej] == [("missing_image", 2)]
    assert m["totals"]["persons_seen"] == 6
    paths["coco"].write_text('{"images": [], "annotations": [')
    assert convert(paths, tmp_path / "out2")[0] == 2
    err = capsys.readouterr().err
    assert "not valid JSON" in err and len(err.strip().splitlines()) == 1
    bad_eft = tmp_path / "eft.json"
    bad_eft.write_text(json.dumps({"ver": 1, "data": [{"parm_pose": [0] * 5}]}))
    write_sample(root)
    assert convert(paths, tmp_path / "out3", eft=bad_eft)[0] == 2
    assert "lacks" in capsys.readouterr().err


def test_loaders_and_targets_carry_ignore_regions(converted):
    from pmmd.data.datasets import Step1CropDataset, Step2Dataset, collate_padded

    ds = Step2Dataset(str(converted), seed=0)
    batch = [ds[i] for i in range(len(ds))]
    for _img, t in batch:
        assert t["ignore_boxes"].shape[1] == 4 and len(t["ignore_boxes"]) >= 1
        for k, v in t.items():
            if torch.is_tensor(v) and v.is_floating_point() and k not in ("boxes_visible", "occlusion"):
                assert torch.isfinite(v).all(), k
    _, padded = collate_padded(batch)
    assert padded["ignore_valid"].sum() == sum(len(t["ignore_boxes"]) for _, t in batch)
    crops = Step1CropDataset(str(converted), seed=0)
    assert len(crops) == 4  # 2 meshed + 1 2D-only person in image 1, 1 meshed in image 2
    _, t = crops[0]
    assert "ignore_boxes" in t


def _mutate_json(path, fn):
    doc = json.loads(path.read_text())
    fn(doc)
    path.write_text(json.dumps(doc))


def _mutate_cliff(path, key, value):
    z = dict(np.load(path))
    z[key] = value
    np.savez(path, **z)


ODD_INPUTS = {  # (which file, how it is broken, what the one line must name)
    "list image_id": ("coco", lambda d: d["annotations"][0].__setitem__("image_id", [d["annotations"][0]["image_id"]]),
                      "annotations[0]['image_id']"),
    "huge annotation id": ("coco", lambda d: d["annotations"][0].__setitem__("id", 2 ** 70), "annotations[0]['id']"),
    "bool image id": ("coco", lambda d: d["images"][0].__setitem__("id", True), "images[0]['id']"),
    "negative box": ("coco", lambda d: d["annotations"][0].__setitem__("bbox", [10, 10, -5, 20]), "bbox"),
    "NaN keypoint": ("coco", lambda d: d["annotations"][0]["keypoints"].__setitem__(0, float("nan")), "keypoints"),
    "list annotId": ("eft", lambda d: d["data"][0].__setitem__("annotId", [1]), "data[0]['annotId']"),
    "huge annotId": ("eft", lambda d: d["data"][0].__setitem__("annotId", 2 ** 70), "data[0]['annotId']"),
    "list imageName": ("eft", lambda d: d["data"][0].__setitem__("imageName", ["a.jpg"]), "data[0]['imageName']"),
    "scalar imgname": ("cliff", ("imgname", np.array("COCO_train2014_000000000036.jpg")), "'imgname'"),
    "float annot_id": ("cliff", ("annot_id", None), "'annot_id'"),
}


@pytest.mark.parametrize("case", sorted(ODD_INPUTS))
def test_odd_types_in_coco_eft_and_cliff_files_are_one_line_errors_naming_file_and_key(case, tmp_path, capsys):
    from pmmd.cli.prepare import main

    paths = write_sample(tmp_path / "root")
    which, how, key = ODD_INPUTS[case]
    if which == "cliff":
        name, value = how
        if value is None:  # the ids as floats
            value = np.load(paths["cliff"])["annot_id"].astype(float) + 0.5
        _mutate_cliff(paths["cliff"], name, value)
    else:
        _mutate_json(paths[which], how)
    rc = main(["coco", "--root", str(tmp_path / "root"), "--split", "train2014", "--eft", str(paths["eft"]),
               "--cliff", str(paths["cliff"]), "--smpl-dir", str(standin_dir()), "--out", str(tmp_path / "out"),
               "--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1, err
    assert paths[which].name in err[0] and key in err[0], err
