"""A benchmark scene for the loaders: N stand-in bodies (NOT SMPL) in an AGORA-like 1280 x 720 view, written
as a pmmd shard through the converters' own record builder, and as the release-style PNGs a loader without
prepared shards reads (1280 x 720 and 3840 x 2160, the two sizes AGORA ships), with the parameters beside them.

Images are photo-like (a smooth random colour field with sensor noise, bodies painted in flat colours with
noise), so that PNG and JPEG sizes and decode times resemble rendered photographs rather than flat test images.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np

from pmmd.body.standin import KID_TEMPLATE_NAME, standin_dir
from pmmd.converters.posing import cached_body_model, pose_bodies
from pmmd.converters.records import Bodies, build_record
from pmmd.record import GENDERS
from pmmd.shards import ShardSpec, ShardWriter

H, W = 720, 1280
SCALE_4K = 3  # 3840 x 2160
FOCAL = 1000.0  # px at 1280 x 720 (AGORA's 720p cameras are about 1000-1500 px)


def _y_up_in_opencv(yaw: float) -> np.ndarray:
    """Axis-angle of R = Rx(pi) Ry(yaw): a y-up body standing in the y-down OpenCV camera frame."""
    from scipy.spatial.transform import Rotation

    return (Rotation.from_euler("x", np.pi) * Rotation.from_euler("y", yaw)).as_rotvec()


def model():
    """The stand-in neutral body model with its kid template (as the converters load it)."""
    return cached_body_model(standin_dir(), "neutral", kid_template=standin_dir() / KID_TEMPLATE_NAME)


def scene_bodies(rng: np.random.Generator, n: int) -> Bodies:
    """``n`` bodies at 3-15 m, spread over the view, some overlapping, one partly out of the image."""
    z = np.sort(rng.uniform(3.0, 15.0, n))
    x = rng.uniform(-0.55, 0.55, n) * z * W / (2 * FOCAL)
    x[0] = -(W / 2 + 10) / FOCAL * z[0]  # the nearest body cut by the left image edge
    y = 0.3 + rng.uniform(-0.05, 0.1, n) * z
    go = np.stack([_y_up_in_opencv(a) for a in rng.uniform(-np.pi, np.pi, n)])
    betas = np.zeros((n, 11))
    betas[:, :10] = rng.normal(0, 0.8, (n, 10))
    bp = rng.normal(0, 0.12, (n, 69))
    bp[:, 3 * 15 + 2] -= 1.2  # arms down
    bp[:, 3 * 16 + 2] += 1.2
    m = model()
    posed = pose_bodies(m, betas.astype(np.float32), go.astype(np.float32), bp.astype(np.float32),
                          np.stack([x, y, z], 1).astype(np.float32))
    K = intrinsics()
    uv = posed["joints"] @ K.T
    j2 = np.concatenate([uv[..., :2] / uv[..., 2:], np.ones(uv.shape[:2] + (1,))], -1)
    return Bodies(person_id=np.arange(n), betas=betas, global_orient=go, body_pose=bp,
                    transl=np.stack([x, y, z], 1), is_kid=np.zeros(n, bool),
                    gender=np.full(n, GENDERS.index("neutral"), np.int8), joints2d=j2, joints3d=posed["joints"],
                    occlusion_source=np.full(n, np.nan), is_valid=np.ones(n, bool))


def intrinsics(scale: int = 1) -> np.ndarray:
    return np.array([[FOCAL * scale, 0, W * scale / 2], [0, FOCAL * scale, H * scale / 2], [0, 0, 1.0]])


def photo(rng: np.random.Generator, h: int, w: int, instance: np.ndarray | None, p: int) -> np.ndarray:
    """A photo-like RGB uint8 image; ``instance`` (at h x w) paints bodies 1..p in flat colours."""
    small = rng.uniform(0, 255, (max(2, h // 48), max(2, w // 48), 3)).astype(np.float32)
    img = cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)
    if instance is not None:
        colors = np.concatenate([np.zeros((1, 3)), rng.uniform(40, 220, (255, 3))]).astype(np.float32)
        body = instance > 0
        img[body] = 0.3 * img[body] + 0.7 * colors[instance[body]]
    img += rng.normal(0, 5, (h, w, 3)).astype(np.float32)
    return np.clip(img, 0, 255).astype(np.uint8)


def write_scene(folder: str | Path, persons: int = 10, images: int = 4, seed: int = 0) -> dict[str, Any]:
    """Write ``images`` scenes of ``persons`` bodies under ``folder``: ``scene.h5`` (a pmmd shard, JPEG q95,
    as ``pmmd-prepare`` stores 1280 x 720 input), ``png720/`` and ``png4k/`` (release-style PNGs) and
    ``params.npz`` (per image: the SMPL parameters a loader without shards poses). Returns the paths."""
    from pmmd.render import render_bodies

    folder = Path(folder)
    (folder / "png720").mkdir(parents=True, exist_ok=True)
    (folder / "png4k").mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    m = model()
    spec = ShardSpec(dataset="bench", split="train", joints2d_format="agora_smpl45",
                     joints3d_format="agora_smpl45", num_joints2d=45, num_joints3d=45, jpeg_quality=95,
                     body_model=m.identity)
    params: dict[str, list] = {k: [] for k in ("betas", "global_orient", "body_pose", "transl", "gender")}
    shard = folder / "scene.h5"
    with ShardWriter(shard, spec) as wr:
        for i in range(images):
            bodies = scene_bodies(rng, persons)
            posed = pose_bodies(m, *(np.asarray(getattr(bodies, k), np.float32)
                                       for k in ("betas", "global_orient", "body_pose", "transl")))
            big = render_bodies(posed["vertices"], m.faces, intrinsics(SCALE_4K), (H * SCALE_4K, W * SCALE_4K),
                                alone=False)
            img4k = photo(rng, H * SCALE_4K, W * SCALE_4K, big.instance, persons)
            img720 = cv2.resize(img4k, (W, H), interpolation=cv2.INTER_AREA)
            name = f"scene_{i:05d}"
            cv2.imwrite(str(folder / "png4k" / f"{name}_3840x2160.png"), cv2.cvtColor(img4k, cv2.COLOR_RGB2BGR))
            cv2.imwrite(str(folder / "png720" / f"{name}_1280x720.png"), cv2.cvtColor(img720, cv2.COLOR_RGB2BGR))
            rec, rejects = build_record(img720, intrinsics(), bodies, m, dataset="bench", split="train",
                                          source=f"{name}.png")
            if rejects or len(rec["global_orient"]) != persons:
                raise RuntimeError(f"scene {i}: {len(rejects)} bodies rejected ({rejects[:1]})")
            wr.add(rec)
            for k in params:
                params[k].append(np.asarray(getattr(bodies, k)))
    np.savez(folder / "params.npz", **{k: np.stack(v) for k, v in params.items()}, K720=intrinsics(),
             K4k=intrinsics(SCALE_4K))
    return {"shard": shard, "png720": sorted((folder / "png720").glob("*.png")),
            "png4k": sorted((folder / "png4k").glob("*.png")), "params": folder / "params.npz"}
