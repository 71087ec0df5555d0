"""A tiny COCO-format dataset with EFT and CLIFF pseudo-GT in their release formats, made with pmmd's stand-in
bodies (NOT SMPL).

``write_sample(root)`` writes ``annotations/person_keypoints_train2014.json`` (COCO's keys), images
``train2014/COCO_train2014_%012d.jpg``, ``eft/COCO2014-All-ver01.json`` (``{"ver", "data"}``, rotation-matrix poses,
weak-perspective crop cameras) and ``cliffGT_v1/coco2014part_cliffGT.npz`` (CLIFF's keys). Keypoints are the
stand-in's joints projected with CLIFF's camera (focal sqrt(W^2 + H^2), principal point (W // 2, H // 2)) plus
``NOISE_PX`` noise, stored as COCO stores them (integer pixel indices). The EFT cameras are made from the same
camera-frame bodies with the inverse of CLIFF's crop-to-full formula, so a correct conversion reprojects to the
keypoints within the noise and a wrong convention does not.

Images and persons (ann ids): image 1 (320 x 240): 101 CLIFF fit, 102 EFT fit, 103 2D only, 104 a crowd;
image 2 (240 x 320): 201 CLIFF and EFT fits (CLIFF wins), 202 no keypoints (an ignore region); image 3: no person.
CLIFF also holds a row for annotation 999, which does not exist.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import cv2
import numpy as np
import torch
from scipy.spatial.transform import Rotation

from pmmd.body import standin_body_model
from pmmd.converters import pseudo_gt
from pmmd.converters.coco import reader
from pmmd.converters.pw3d.sample import _image as shaded_image

NOISE_PX = 0.7
SPLIT = "train2014"
# image id, (H, W), persons: (ann id, kind, (x offset m, depth m)) with kind cliff / eft / both / 2d / crowd / none
IMAGES = (
    (36, (240, 320), ((101, "cliff", (-0.9, 4.2)), (102, "eft", (0.4, 5.0)), (103, "2d", (1.4, 6.0)),
                      (900100104, "crowd", (0.0, 9.0)))),
    (49, (320, 240), ((201, "both", (-0.1, 3.6)), (202, "none", (0.7, 7.0)))),
    (61, (240, 320), ()),
)
GHOST_ANNOT_ID = 999  # a CLIFF row for an annotation that is not in the JSON


def file_name(image_id: int) -> str:
    return f"COCO_{SPLIT}_{image_id:012d}.jpg"


def _body(rng: np.random.Generator, x: float, z: float) -> dict[str, np.ndarray]:
    go = (Rotation.from_euler("y", rng.uniform(-0.6, 0.6)) * Rotation.from_euler("x", np.pi)).as_rotvec()
    return dict(betas=rng.normal(0, 0.6, 10), global_orient=go, body_pose=rng.normal(0, 0.12, 69),
                transl=np.array([x, -0.25, z]))


def pose(model, b: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (V, 3) and joints (45, 3) of one stand-in body of :func:`_body`, float64."""
    with torch.no_grad():
        out = model(np.concatenate([b["betas"], [0.0]])[None], b["global_orient"][None], b["body_pose"][None],
                    b["transl"][None])
    return out["vertices"][0].double().numpy(), out["joints"][0].double().numpy()


def _rle(mask: np.ndarray) -> dict:
    """COCO's uncompressed RLE (column-major run lengths, starting with a run of zeros)."""
    flat = mask.T.ravel().astype(np.uint8)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], flat, [1 - flat[-1]]]))) if flat.size else np.zeros(0)
    counts = np.diff(np.concatenate([[0], edges])).tolist()
    return {"counts": [int(c) for c in counts], "size": [int(mask.shape[0]), int(mask.shape[1])]}


def _annotation(aid: int, iid: int, kp_idx: np.ndarray, vis: np.ndarray, box: np.ndarray) -> dict:
    kp = np.zeros((17, 3))
    kp[vis > 0, :2] = kp_idx[vis > 0]
    kp[:, 2] = vis
    x0, y0, x1, y1 = box
    return {"id": aid, "image_id": iid, "category_id": 1, "iscrowd": 0, "num_keypoints": int((vis > 0).sum()),
            "keypoints": [int(v) for v in kp.ravel()], "bbox": [round(float(v), 2) for v in (x0, y0, x1 - x0, y1 - y0)],
            "area": round(float((x1 - x0) * (y1 - y0)), 2),
            "segmentation": [[float(x0), float(y0), float(x1), float(y0), float(x1), float(y1), float(x0), float(y1)]]}


def write_sample(root: str | os.PathLike, seed: int = 0, layout: tuple = IMAGES) -> dict[str, Path]:
    """Write the sample under ``root`` (``layout``: entries like :data:`IMAGES`); returns the paths of the COCO
    JSON, the EFT JSON and the CLIFF NPZ."""
    root = Path(root)
    rng = np.random.default_rng(seed)
    model = standin_body_model("neutral", kid=False)
    images, anns, eft, cliff = [], [], [], []
    for iid, (h, w), persons in layout:
        f = pseudo_gt.cliff_focal(w, h)
        K = pseudo_gt.intrinsics(w, h, f)
        images.append({"id": iid, "file_name": file_name(iid), "height": h, "width": w, "license": 1,
                       "coco_url": "", "date_captured": "2013-11-14 11:18:45", "flickr_url": ""})
        verts = []
        for aid, kind, (x, z) in persons:
            if kind == "crowd":
                box = np.array([0.05 * w, 0.55 * h, 0.35 * w, 0.95 * h])
                mask = np.zeros((h, w), np.uint8)
                mask[int(box[1]):int(box[3]), int(box[0]):int(box[2])] = 1
                x0, y0, x1, y1 = box
                anns.append({"id": aid, "image_id": iid, "category_id": 1, "iscrowd": 1, "num_keypoints": 0,
                             "keypoints": [0] * 51, "bbox": [float(x0), float(y0), float(x1 - x0), float(y1 - y0)],
                             "area": float(mask.sum()), "segmentation": _rle(mask)})
                continue
            b = _body(rng, x, z)
            v, j = pose(model, b)
            verts.append(v)
            uv_v = (v @ K.T)[:, :2] / v[:, 2:3]
            box = np.concatenate([np.clip(uv_v.min(0), 0, [w, h]), np.clip(uv_v.max(0), 0, [w, h])])
            coco3d = j[reader.SMPL45_TO_COCO17]
            uv = (coco3d @ K.T)[:, :2] / coco3d[:, 2:3] + rng.normal(0, NOISE_PX, (17, 2))
            idx = np.round(uv - reader.KEYPOINT_PIXEL_OFFSET)  # COCO stores integer pixel indices
            inside = (idx[:, 0] >= 0) & (idx[:, 0] < w) & (idx[:, 1] >= 0) & (idx[:, 1] < h)
            vis = np.where(inside, 2, 0)
            vis[inside & (rng.random(17) < 0.15)] = 1  # labelled but occluded
            if kind == "none":
                vis[:] = 0
            anns.append(_annotation(aid, iid, idx, vis, box))
            centre = (box[:2] + box[2:]) / 2
            scale = 1.2 * float(max(box[2] - box[0], box[3] - box[1])) / 200  # SPIN's box
            if kind in ("cliff", "both"):
                cliff.append(_cliff_row(iid, aid, centre, scale, idx, vis, b, f, j))
            if kind in ("eft", "both"):
                eft.append(_eft_row(iid, aid, centre, scale, idx, vis, b, K))
        img = shaded_image(rng, (h, w), verts, model.faces, K)
        path = root / SPLIT / file_name(iid)
        path.parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(path), img, [cv2.IMWRITE_JPEG_QUALITY, 92])
    if cliff:
        cliff.append(dict(cliff[0], annot_id=GHOST_ANNOT_ID))
    coco = {"info": {"description": "pmmd COCO-format sample (stand-in bodies, NOT SMPL)", "version": "1.0",
                     "year": 2014}, "licenses": [{"id": 1, "name": "CC BY 4.0", "url": ""}],
            "images": images, "annotations": anns,
            "categories": [{"supercategory": "person", "id": 1, "name": "person", "keypoints": list(KEYPOINT_NAMES),
                            "skeleton": [list(s) for s in SKELETON]}]}
    paths = {"coco": reader.annotation_file(root, SPLIT), "eft": root / "eft" / "COCO2014-All-ver01.json",
             "cliff": root / "cliffGT_v1" / "coco2014part_cliffGT.npz"}
    for p in paths.values():
        p.parent.mkdir(parents=True, exist_ok=True)
    paths["coco"].write_text(json.dumps(coco), encoding="utf-8")
    paths["eft"].write_text(json.dumps({"ver": 0.1, "data": eft}), encoding="utf-8")
    np.savez(paths["cliff"], **{k: np.array([r[k] for r in cliff]) for k in pseudo_gt.CLIFF_KEYS})
    (root / "README.txt").write_text(
        "pmmd's COCO / EFT / CLIFF-format sample: release layouts and keys, bodies from pmmd's stand-in body model "
        "(NOT SMPL).\nConvert it with the stand-in folder as --smpl-dir (pmmd-prepare coco --sample does this).\n")
    return paths


KEYPOINT_NAMES = ("nose", "left_eye", "right_eye", "left_ear", "right_ear", "left_shoulder", "right_shoulder",
                  "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_hip", "right_hip", "left_knee",
                  "right_knee", "left_ankle", "right_ankle")
SKELETON = ((16, 14), (14, 12), (17, 15), (15, 13), (12, 13), (6, 12), (7, 13), (6, 7), (6, 8), (7, 9), (8, 10),
            (9, 11), (2, 3), (1, 2), (1, 3), (2, 4), (3, 5), (4, 6), (5, 7))  # COCO's, 1-based


def _spin24(idx: np.ndarray, vis: np.ndarray) -> np.ndarray:
    part = np.zeros((24, 3))
    part[reader.COCO17_TO_SPIN24, :2] = idx
    part[reader.COCO17_TO_SPIN24, 2] = (vis > 0).astype(float)
    part[part[:, 2] == 0, :2] = 0
    return part


def _cliff_row(iid, aid, centre, scale, idx, vis, b, focal, joints) -> dict:
    S = np.zeros((24, 4))
    S[reader.COCO17_TO_SPIN24, :3] = joints[reader.SMPL45_TO_COCO17] - joints[0]
    S[reader.COCO17_TO_SPIN24, 3] = 1.0
    S[14, :] = (0.0, 0.0, 0.0, 1.0)  # SPIN's pelvis slot
    return {"imgname": f"{SPLIT}/{file_name(iid)}", "center": centre, "scale": scale, "part": _spin24(idx, vis),
            "annot_id": aid, "pose": np.concatenate([b["global_orient"], b["body_pose"]]), "shape": b["betas"],
            "has_smpl": 1.0, "global_t": b["transl"], "focal_l": focal, "S": S}


def _eft_row(iid, aid, centre, scale, idx, vis, b, K) -> dict:
    bs = 200 * scale
    tz = b["transl"][2]
    s = 2 * K[0, 0] / (bs * tz)  # inverse of reader.crop_to_full
    tx = b["transl"][0] - 2 * (centre[0] - K[0, 2]) / (bs * s)
    ty = b["transl"][1] - 2 * (centre[1] - K[1, 2]) / (bs * s)
    rot = Rotation.from_rotvec(np.concatenate([b["global_orient"], b["body_pose"]]).reshape(24, 3)).as_matrix()
    gt49 = np.zeros((49, 3))
    gt49[25:] = _spin24(idx, vis)
    op18 = np.zeros(18, int)
    return {"parm_pose": rot.tolist(), "parm_shape": b["betas"].tolist(), "parm_cam": [s, tx, ty],
            "bbox_scale": scale, "bbox_center": centre.tolist(), "joint_validity_openpose18": op18.tolist(),
            "smpltype": "smpl", "annotId": aid, "imageName": file_name(iid), "subjectId": f"{aid}",
            "gt_keypoint_2d": gt49.tolist()}
