"""The rejected-persons rule: every person of a written image is a labelled person or a marked region (an ignore
box, unlabelled pixels), never background; a person that cannot be located rejects its image; the writer and
``pmmd-inspect --verify`` refuse output that breaks the rule (docs/shard-format.md, "Rejected persons")."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pmmd.body import standin_body_model
from pmmd.converters.posing import POSE_PARAMS, pose_bodies
from pmmd.converters.records import Bodies, box_from_joints2d, build_joints_record, build_record
from pmmd.converters.rejected import finish_image, marked_reject, union_box
from pmmd.geometry import project, whole_body_box
from pmmd.geometry.projection import front_part_box
from pmmd.record import INSTANCE_UNLABELLED
from pmmd.shards import Reject, ShardDataset
from pmmd.shards.inspect import verify
from pmmd.shards.ledger import read_ledger

from tests.helpers.shards import records, write

H, W = 240, 320
K = np.array([[300.0, 0, W / 2], [0, 300.0, H / 2], [0, 0, 1]])


@pytest.fixture(scope="module")
def model():
    return standin_body_model("neutral", kid=False)


def bodies(x: list[float], z: list[float], **kw) -> Bodies:
    """P upright stand-in bodies at camera-frame x (m) and depth z (m), with their projected joints as 2D joints."""
    p = len(x)
    b = Bodies(person_id=np.arange(p) + 10, betas=np.zeros((p, 11)),
                 global_orient=np.tile([np.pi, 0.0, 0.0], (p, 1)), body_pose=np.zeros((p, 69)),
                 transl=np.stack([x, np.full(p, 0.2), z], 1), is_kid=np.zeros(p, bool), gender=np.zeros(p, np.int8),
                 joints2d=np.zeros((p, 45, 3)), joints3d=np.full((p, 45, 3), np.nan),
                 occlusion_source=np.full(p, np.nan), is_valid=np.ones(p, bool), **kw)
    return b


def posed_joints2d(model, b: Bodies) -> np.ndarray:
    r = pose_bodies(model, *(np.asarray(getattr(b, n), np.float32) for n in POSE_PARAMS))
    uv = project(r["joints"], K)
    return np.concatenate([uv, np.ones(uv.shape[:2] + (1,))], -1), r["vertices"]


def build(model, b, **kw):
    return build_record(np.zeros((H, W, 3), np.uint8), K, b, model, dataset="t", split="train", source="a.jpg",
                          **kw)


def test_a_person_rejected_before_posing_is_an_ignore_box_of_its_2d_joints(model):
    b = bodies([-0.8, 0.8], [5.0, 5.0])
    b.joints2d, _ = posed_joints2d(model, b)
    b.reject[1] = ("missing_fit", "no fit file")  # its parameters are unusable, its 2D joints are known
    rec, rejects = build(model, b)
    assert rec["person_id"].tolist() == [10] and [r.mark for r in rejects] == ["ignore_box"]
    want = box_from_joints2d(b.joints2d[1])
    assert np.array_equal(rec["ignore_boxes"], want[None]) and rejects[0].box == tuple(float(v) for v in want)
    # its box's background is unlabelled (no silhouette could be rendered), the labelled person keeps its pixels
    x0, y0, x1, y1 = np.round(want).astype(int)
    win = rec["instance"][max(y0, 0) + 1:y1 - 1, max(x0, 0) + 1:x1 - 1]
    assert win.size and ((win == INSTANCE_UNLABELLED) | (win == 1)).all()
    assert (rec["instance"] == 1).sum() > 100
    items = finish_image(rec, rejects)
    assert items[0] is rec and items[1:] == rejects


def test_a_rendered_rejected_person_keeps_its_silhouette_and_gets_its_mesh_box(model):
    b = bodies([-0.8, 0.8], [5.0, 5.0])
    b.joints2d, verts = posed_joints2d(model, b)
    b.filtered[0] = ("invalid", "the dataset's validity flag")
    rec, rejects = build(model, b)
    want = union_box(whole_body_box(verts[0], K)[0], box_from_joints2d(b.joints2d[0]))
    assert np.allclose(rec["ignore_boxes"], want[None], atol=1e-3)
    # exact silhouette: 255 only on the body (the trusted render), the rest of its box stays background
    un = rec["instance"] == INSTANCE_UNLABELLED
    assert un.sum() > 100
    x0, y0, x1, y1 = want
    assert un.sum() < 0.8 * (x1 - x0) * (y1 - y0)


def test_a_fit_refuted_by_the_check_marks_its_whole_box(model):
    b = bodies([-0.8, 0.8], [5.0, 5.0])
    b.joints2d, _ = posed_joints2d(model, b)
    b.joints2d[0, :, :2] += (60.0, 0.0)  # the dataset's joints lie elsewhere: the mesh is not trusted

    def check(posed, bs):
        return [("reprojection", "far from the joints") if k == 10 else None for k in bs.person_id[posed.index]]

    rec, rejects = build(model, b, check=check)
    box = np.asarray(rejects[0].box)
    assert rejects[0].mark == "ignore_box" and box[2] >= box_from_joints2d(b.joints2d[0])[2]  # the union
    x0, y0, x1, y1 = np.ceil(box - 0.5).astype(int)
    win = rec["instance"][max(y0, 0):min(y1, H), max(x0, 0):min(x1, W)]
    assert ((win == INSTANCE_UNLABELLED) | (win == 1)).all()


def test_behind_the_camera_straddling_is_marked_wholly_behind_is_not_in_the_image(model):
    b = bodies([0.0, 0.0, 0.9], [0.05, -2.0, 5.0])  # straddles the camera plane; wholly behind; fine
    b.joints2d, verts = posed_joints2d(model, b)
    rec, rejects = build(model, b)
    by = {r.person_id: r for r in rejects}
    assert by[10].reason == by[11].reason == "behind_camera"
    assert by[11].mark == "not_in_image" and by[11].box is None
    assert by[10].mark == "ignore_box"
    want = front_part_box(verts[0], model.faces, K, (H, W))
    assert np.allclose(by[10].box, want) and 0 <= want[0] < want[2] <= W and 0 <= want[1] < want[3] <= H
    assert np.array_equal(rec["ignore_boxes"], np.float32(want)[None])


def test_front_part_box_holds_the_crossing_points():
    tri = np.array([[0, 1, 2]])
    v = np.array([[0.0, 0.0, 2.0], [1.0, 0.0, -2.0], [0.0, 0.5, 2.0]])
    # the front vertices project to (160, 120) and (160, 195); both edges to the vertex behind the camera cross
    # z = 1 mm at x = 0.5 m (u = 150160 px), one at y = 0.25 m (v = 75120 px): clipped to the image
    assert np.array_equal(front_part_box(v, tri, K, (H, W)), [160.0, 120.0, W, H])
    v[1] = [-0.2, 0.1, 4.0]  # wholly in front: the box of its projected vertices
    assert np.allclose(front_part_box(v, tri, K, (H, W)), [145.0, 120.0, 160.0, 195.0])
    assert front_part_box(v - [0, 0, 5], tri, K, (H, W)) is None  # wholly behind
    assert front_part_box(v + [5, 0, 0], tri, K, (H, W)) is None  # in front, outside the image


def test_an_unlocatable_person_rejects_the_image(model):
    b = bodies([-0.8, 0.8], [5.0, 5.0])
    b.joints2d, _ = posed_joints2d(model, b)
    b.joints2d[1] = np.nan
    b.reject[1] = ("bad_row", "nothing usable")
    rec, rejects = build(model, b)
    assert rejects[0].mark == "unlocated"
    items = finish_image(rec, rejects)
    assert isinstance(items[0], Reject) and items[0].reason == "unlocated_person" and items[0].num_persons == 1
    assert items[0].person_id is None and items[1:] == rejects


def test_drop_image_rejects_every_image_holding_a_marked_person(model):
    b = bodies([-0.8, 0.8, 30.0], [5.0, 5.0, 5.0])  # the third is far outside the image
    b.joints2d, _ = posed_joints2d(model, b)
    b.filtered[1] = ("invalid", "flag")
    rec, rejects = build(model, b)
    assert {r.person_id: r.mark for r in rejects} == {11: "ignore_box", 12: "not_in_image"}
    items = finish_image(rec, rejects, "drop-image")
    assert items[0].reason == "rejected_person" and items[0].num_persons == 1
    assert [r.mark for r in items[1:]] == ["image_rejected", "not_in_image"]
    b.filtered[1] = None  # only a person outside the image: the image is written either way
    rec, rejects = build(model, b)
    assert finish_image(rec, rejects, "drop-image")[0] is rec


def test_joints_only_persons_are_marked_by_their_joints(model):
    j2 = np.zeros((2, 17, 3))
    j2[..., 0] = np.linspace(40, 90, 17)
    j2[..., 1] = np.linspace(30, 200, 17)
    j2[..., 2] = 1.0
    j2[1, :, 0] += 150
    j3 = np.ones((2, 17, 3)) * 4.0
    j3[1, 3] = np.nan  # one NaN 3D joint: the person cannot be labelled, its 2D joints locate it
    rec, rejects = build_joints_record(np.zeros((H, W, 3), np.uint8), K, np.array([0, 1]), j2, j3, dataset="t",
                                         split="train", source="f#000001")
    assert rec["person_id"].tolist() == [0] and rejects[0].reason == "nan_joints"
    assert rejects[0].mark == "ignore_box" and np.array_equal(rec["ignore_boxes"][0], box_from_joints2d(j2[1]))
    for box in (rec["bbox_body"][0], rec["ignore_boxes"][0]):  # no mesh: both boxes' pixels are unlabelled
        x0, y0, x1, y1 = np.ceil(box - 0.5).astype(int)
        assert (rec["instance"][y0:y1, x0:x1] == INSTANCE_UNLABELLED).all()
    j2[1, :, 2] = 0.0  # and without 2D joints it cannot be located: the frame is rejected
    rec, rejects = build_joints_record(np.zeros((H, W, 3), np.uint8), K, np.array([0, 1]), j2, j3, dataset="t",
                                         split="train", source="f#000001")
    assert finish_image(rec, rejects)[0].reason == "unlocated_person"


def test_the_writer_refuses_a_written_image_with_an_unmarked_rejected_person(tmp_path):
    r = records(1)[0]
    with pytest.raises(ValueError, match="without their mark"):
        write(tmp_path / "shard-00000.h5", [r], rejects=[Reject(r["source"], "reprojection", "x", person_id=7)])
    box = (1.0, 2.0, 30.0, 40.0)
    with pytest.raises(ValueError, match="not among the image's ignore_boxes"):
        write(tmp_path / "shard-00001.h5", [r], rejects=[Reject(r["source"], "reprojection", "x", person_id=7,
                                                                 mark="ignore_box", box=box)])
    r["ignore_boxes"] = np.array([box], np.float32)
    (tmp_path / "ok").mkdir()
    write(tmp_path / "ok" / "shard-00000.h5", [r], rejects=[Reject(r["source"], "reprojection", "x", person_id=7,
                                                            mark="ignore_box", box=box),
                                                     Reject(r["source"], "outside_image", "x", person_id=8,
                                                            mark="not_in_image")])
    assert verify([tmp_path / "ok" / "shard-00000.h5"], progress=False)[0] == []


def test_verify_flags_output_written_without_the_rule(tmp_path, monkeypatch):
    import pmmd.shards.writer as writer

    monkeypatch.setattr(writer, "unmarked_persons", lambda rows, written: [])  # a writer that knew no rule
    r = records(1)[0]
    write(tmp_path / "shard-00000.h5", [r], rejects=[Reject(r["source"], "invalid", "x", person_id=3)])
    problems, _ = verify([tmp_path / "shard-00000.h5"], progress=False)
    assert len(problems) == 1 and "stand there unmarked" in problems[0] and "person 3 (invalid)" in problems[0]


def test_reject_marks_are_checked_and_written_to_the_ledger_row():
    row = Reject("a.jpg", "invalid", "x", person_id=2, mark="ignore_box", box=(1, 2, 3, 4)).to_dict()
    assert row["mark"] == "ignore_box" and row["box"] == [1.0, 2.0, 3.0, 4.0]
    assert "mark" not in Reject("a.jpg", "missing_image", "x", num_persons=2).to_dict()
    with pytest.raises(ValueError, match="mark"):
        Reject("a.jpg", "missing_image", "x", mark="ignore_box")
    with pytest.raises(ValueError, match="mark"):
        Reject("a.jpg", "invalid", "x", person_id=1, mark="hidden")
    with pytest.raises(ValueError, match="finite"):
        Reject("a.jpg", "invalid", "x", person_id=1, mark="ignore_box", box=(0, 0, np.nan, 1))


# ------------------------------------------------------------------------------- the built-in AGORA sample
@pytest.fixture(scope="module")
def agora(tmp_path_factory):
    from pmmd.cli.prepare import main

    out = tmp_path_factory.mktemp("agora_rule")
    assert main(["agora", "--sample", "--out", str(out / "ignore"), "--no-progress"]) == 0
    assert main(["agora", "--sample", "--out", str(out / "drop"), "--no-progress",
                 "--rejected-persons", "drop-image"]) == 0
    return out


KID_IMAGE = "images/train/ag_trainset_pmmd_bfh_hdri_50mm_5_10_00000_1280x720.png"


def test_agora_sample_marks_its_occluded_invalid_kid(agora):
    rows = read_ledger(agora / "ignore" / "rejects.jsonl")
    kid = next(r for r in rows if r["source"] == KID_IMAGE and r["reason"] == "invalid")
    assert kid["mark"] == "ignore_box"
    ds = ShardDataset(str(agora / "ignore"))
    rec = next(ds[i] for i in range(len(ds)) if ds.source(i) == KID_IMAGE)
    assert kid["person_id"] not in rec["person_id"].tolist()
    assert (np.asarray(kid["box"], np.float32) == rec["ignore_boxes"]).all(1).any()
    assert verify([agora / "ignore"], progress=False)[0] == []
    m = json.loads((agora / "ignore" / "manifest.json").read_text())
    assert m["options"]["rejected_persons"] == "ignore"
    for r in rows:  # every person reject of a written image is marked or was outside it
        assert r["person_id"] is None or r["mark"] in ("ignore_box", "not_in_image")


def test_agora_sample_drop_image_rejects_the_kids_image(agora):
    m = json.loads((agora / "drop" / "manifest.json").read_text())
    assert m["options"]["rejected_persons"] == "drop-image"
    rows = read_ledger(agora / "drop" / "rejects.jsonl")
    img = [r for r in rows if r["person_id"] is None]
    assert [(r["source"], r["reason"]) for r in img] == [(KID_IMAGE, "rejected_person")]
    ds = ShardDataset(str(agora / "drop"))
    assert KID_IMAGE not in {ds.source(i) for i in range(len(ds))}
    t = m["totals"]
    assert t["images_written"] == t["images_seen"] - 1 and t["persons_in_rejected_images"] == img[0]["num_persons"]
    assert verify([agora / "drop"], progress=False)[0] == []


def test_a_box_of_no_area_in_the_image_is_unlocated_outside_it_not_in_the_image():
    point = np.array([50.0, 60.0, 50.0, 60.0])  # one 2D joint: a person is there, its box marks no pixel
    assert marked_reject("a.jpg", 1, ("few_keypoints", "x"), point, (H, W)).mark == "unlocated"
    assert marked_reject("a.jpg", 1, ("few_keypoints", "x"), point + [400, 0, 400, 0], (H, W)).mark == "not_in_image"
    r = marked_reject("a.jpg", 1, ("few_keypoints", "x"), np.array([-20.0, 5, -10, 30]), (H, W))
    assert r.mark == "not_in_image" and r.box == (-20.0, 5.0, -10.0, 30.0)
    assert marked_reject("a.jpg", 1, ("nan_params", "x"), None, (H, W)).mark == "unlocated"
    assert marked_reject("a.jpg", 1, ("outside_image", "x"), None, (H, W), seen_outside=True).mark == "not_in_image"
