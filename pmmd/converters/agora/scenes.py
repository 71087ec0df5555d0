"""Generated AGORA-format sets: ``pmmd-prepare agora --sample --images N --seed S``.

``write_scenes(folder, num_images, seed)`` writes the built-in sample's release layout (:mod:`.sample`: camera
dataframes, SMPL fit pickles of pmmd's stand-in body model, the kid template, 1280x720 PNGs, ``gt_joints_2d/3d``
on the sample's independent path) for ``num_images`` scenes drawn from ``seed`` alone, so the same N and S give
the same bytes in every file. Per image:

- a camera kind (:data:`CAMERAS`): hdri (50 mm, level, 1.7 m up), cam00-cam03 (18 mm, 2.65 m up, pitched 30
  degrees down), ag2 (28 mm, pitched 15 degrees) or a dataframe camera (28 mm, level, 1.7-2.7 m up, any yaw);
- 1-12 persons, pelvis 1.8-27 m from the camera (:data:`DEPTHS`, log-uniform per kind), a fifth of them kids,
  some across the image border or fully outside it, a quarter standing behind an earlier one, some adult fits
  with an 11th beta;
- one of :data:`FEATURES` in turn (from a seeded start), so every N >= 6 holds each: a person at 1.8-2.5 m, one
  near the far end of the range, one cut by the left or right border, a kid hidden behind an adult, a crowd of
  three overlapping persons, two more kids.

The image comes from the z-buffer render that also gives the dataframe's ``occlusion`` (:func:`scene_image`):
a sky gradient and a textured ground plane under the scene's camera, upright boxes standing on the ground as
clutter, each body Lambert-shaded from its depth map's normals in its own skin, shirt, trousers and shoe colours,
then a slight blur (no per-pixel noise: it would double the PNG's size and encoding time).
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import cv2
import numpy as np

from pmmd.converters.agora import reader
from pmmd.converters.agora.sample import SCENES, SPLIT, _image_bodies, _rodrigues, _write_dataframe, start_release
from pmmd.render.common import RenderResult
from pmmd.threads import WORKER_THREADS, process_threads

# (camera kind, share of the images, scene stems whose names choose that camera: sample.SCENES)
CAMERAS = (("hdri", 0.15, SCENES[0:1]), ("cam00", 0.1, SCENES[1:2]), ("cam01", 0.1, SCENES[2:3]),
           ("cam02", 0.1, SCENES[3:4]), ("cam03", 0.1, SCENES[4:5]), ("ag2", 0.15, SCENES[5:6]),
           ("dataframe", 0.3, SCENES[6:8]))
DEPTHS = {"hdri": (2.0, 27.0), "cam0": (1.8, 16.0), "ag2": (1.8, 22.0), "dataframe": (1.8, 27.0)}  # pelvis z, m
CAM_Z_CM = (0.0, 100.0)  # dataframe cameras' camZ: 1.7-2.7 m above the ground (the 1.7 m ground-plane offset)
PERSONS = (1, 12)  # persons per image before the feature's
KID_SHARE, BEHIND_SHARE, ELEVEN_BETAS_SHARE = 0.2, 0.25, 0.05
FEATURES = ("near", "far", "border", "hidden_kid", "crowd", "kids")
IMAGES_PER_DATAFRAME = 64  # = pmmd-prepare agora's --images-per-unit default: one shard per dataframe
BACKGROUND_STEP = 4  # the background is computed on every 4th pixel and upsampled
CLUTTER = 8  # at most this many boxes per image
SKIN = ((255, 224, 196), (234, 192, 160), (198, 144, 108), (141, 94, 62), (92, 60, 40))  # RGB


def _world_to_camera(cam: reader.Camera) -> np.ndarray:
    """(3, 3) rotation of OpenCV-world directions into the camera frame: Rx(pitch) Ry(-camYaw)."""
    return _rodrigues(np.deg2rad(cam.pitch_deg), 0.0) @ _rodrigues(0.0, np.deg2rad(-cam.yaw_deg))


def _depth_range(cam: reader.Camera, K: np.ndarray) -> tuple[float, float]:
    """(nearest, farthest) pelvis depth in metres for the persons of a scene under ``cam``; under a level camera
    higher than 1.5 m, from the depth at which a point 1.5 m above the ground lies 5 % of the image height above
    its bottom edge (nearer persons would show no more than their heads)."""
    lo, hi = DEPTHS["cam0" if cam.kind.startswith("cam0") else cam.kind]
    if cam.pitch_deg == 0.0:
        height = -float(reader.camera_position(cam)[1])
        lo = max(lo, (height - 1.5) * K[1, 1] / (0.45 * reader.SIZE_720[0]))
    return lo, hi


def draw_scene(rng: np.random.Generator, img: int, feature: str) -> tuple[str, dict, reader.Camera, list[dict]]:
    """Image ``img``'s stem (file name without ``.png``), dataframe camera values, camera and persons (the
    sample's person dicts: role, kid, depth = pelvis z in metres, u = pelvis column at 1280x720, betas11)."""
    kinds = [c[0] for c in CAMERAS]
    kind = kinds[int(rng.choice(len(CAMERAS), p=[c[1] for c in CAMERAS]))]
    scenes = dict((c[0], c[2]) for c in CAMERAS)[kind]
    stem = f"{scenes[int(rng.integers(len(scenes)))]}_{img:05d}"
    cam_vals = dict(camX=float(rng.uniform(-600, 600)), camY=float(rng.uniform(-600, 600)),
                    camZ=float(rng.uniform(*CAM_Z_CM)), camYaw=float(rng.uniform(-180, 180)))
    cam = reader.camera_for_image(stem + ".png", **cam_vals)
    K = reader.intrinsics(cam, reader.SIZE_720)
    lo, hi = _depth_range(cam, K)
    w = reader.SIZE_720[1]

    def depth() -> float:
        return float(np.exp(rng.uniform(np.log(lo), np.log(hi))))

    def person(role: str, z: float, u: float, kid: bool | None = None) -> dict:
        kid = bool(rng.random() < KID_SHARE) if kid is None else kid
        return dict(role=role, kid=kid, depth=float(np.clip(z, lo, hi)), u=float(u),
                    betas11=bool(not kid and rng.random() < ELEVEN_BETAS_SHARE))

    people: list[dict] = []
    for k in range(int(rng.integers(PERSONS[0], PERSONS[1] + 1))):
        if k and rng.random() < BEHIND_SHARE:  # behind an earlier person, partly or wholly hidden
            front = people[int(rng.integers(k))]
            people.append(person("behind", front["depth"] * rng.uniform(1.2, 2.0),
                                 front["u"] + rng.normal(0.0, 0.03 * w)))
        else:
            people.append(person("normal", depth(), rng.uniform(-0.05, 1.05) * w))
    if feature == "near":
        people[0].update(role="near", depth=float(max(lo, rng.uniform(1.8, 2.5))), u=float(rng.uniform(0.3, 0.7) * w))
    elif feature == "far":
        people[0].update(role="far", depth=float(rng.uniform(0.8 * hi, hi)))
    elif feature == "border":
        people.append(person("truncated", depth(), (0.0 if rng.random() < 0.5 else w) + rng.normal(0.0, 0.02 * w)))
    elif feature == "hidden_kid":
        z, u = float(np.exp(rng.uniform(np.log(lo), np.log(max(lo, hi / 2))))), rng.uniform(0.2, 0.8) * w
        people += [person("front", z, u, kid=False), person("hidden_kid", z * rng.uniform(1.5, 2.0), u, kid=True)]
    elif feature == "crowd":
        z, u = depth(), rng.uniform(0.2, 0.8) * w
        people += [person("crowd", z + rng.normal(0.0, 0.4), u + rng.normal(0.0, 0.04 * w)) for _ in range(3)]
    elif feature == "kids":
        people += [person("kid", depth(), rng.uniform(0.1, 0.9) * w, kid=True) for _ in range(2)]
    return stem, cam_vals, cam, people


def _background(cam: reader.Camera, K: np.ndarray, size: tuple[int, int], rng: np.random.Generator) -> np.ndarray:
    """(H, W, 3) float32 RGB: a sky gradient above the horizon and, below it, the ground plane under the camera
    with a checker of random tile size blended with a random two-tone wave, fading into the horizon's haze;
    computed on every :data:`BACKGROUND_STEP`-th pixel and upsampled bilinearly."""
    h, w = size
    s = BACKGROUND_STEP
    x = (((np.arange(w // s) + 0.5) * s - K[0, 2]) / K[0, 0]).astype(np.float32)[None, :]
    y = (((np.arange(h // s) + 0.5) * s - K[1, 2]) / K[1, 1]).astype(np.float32)[:, None]
    A = _world_to_camera(cam).astype(np.float32)
    # world direction of the ray through (x, y, 1): A^T (x, y, 1), one (h/s, w/s) array per component
    dx, dy, dz = (x * A[0, i] + y * A[1, i] + A[2, i] for i in range(3))
    p = reader.camera_position(cam)
    horizon, zenith = rng.uniform(150, 240, 3), rng.uniform(60, 210, 3)
    elev = np.clip(-dy / np.sqrt(dx * dx + dy * dy + dz * dz), 0.0, 1.0)
    img = horizon + (zenith - horizon) * np.sqrt(elev)[..., None]
    down = dy > 1e-4
    t = -p[1] / dy[down]  # ray length to the ground (y = 0; the camera is above it, y down)
    gx, gz = p[0] + t * dx[down], p[2] + t * dz[down]
    tile, freq, phase = rng.uniform(0.4, 3.0), rng.uniform(0.05, 0.8, 2), rng.uniform(0.0, 2 * np.pi, 2)
    checker = (np.floor(gx / tile) + np.floor(gz / tile)) % 2
    wave = 0.5 + 0.5 * np.sin(gx * freq[0] + phase[0]) * np.sin(gz * freq[1] + phase[1])
    share = rng.uniform(0.2, 0.8)
    g0, g1 = rng.uniform(30, 210, (2, 3))
    mix = (share * checker + (1 - share) * wave)[:, None]
    fade = np.exp(-t / rng.uniform(30.0, 120.0))[:, None]
    img[down] = (g0 + (g1 - g0) * mix) * fade + horizon * (1 - fade)
    return cv2.resize(img.astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR)


def _clutter(img: np.ndarray, cam: reader.Camera, K: np.ndarray, rng: np.random.Generator) -> None:
    """Draw up to :data:`CLUTTER` flat-coloured upright boxes (0.2-2.5 m wide, 0.3-3.5 m tall, facing the camera)
    standing on the ground 3-45 m ahead into ``img`` (H, W, 3) float32, farthest first."""
    height = -float(reader.camera_position(cam)[1])
    pitch = _rodrigues(np.deg2rad(cam.pitch_deg), 0.0)
    boxes = []
    for _ in range(int(rng.integers(0, CLUTTER + 1))):
        ahead = float(np.exp(rng.uniform(np.log(3.0), np.log(45.0))))
        side, width, tall = rng.uniform(-0.8, 0.8) * ahead, rng.uniform(0.2, 2.5), rng.uniform(0.3, 3.5)
        colour = tuple(float(c) for c in rng.uniform(25, 235, 3))
        # corners in the camera's yaw frame (x right, y down, z ahead; the ground at y = height), then pitched
        corners = np.array([[side - width / 2, height, ahead], [side + width / 2, height, ahead],
                            [side + width / 2, height - tall, ahead], [side - width / 2, height - tall, ahead]])
        boxes.append((ahead, corners @ pitch.T, colour))
    for _, pts, colour in sorted(boxes, key=lambda b: -b[0]):
        if (pts[:, 2] < 0.3).any():
            continue
        uv = pts @ K.T
        uv = np.clip(uv[:, :2] / uv[:, 2:3], -1e4, 1e4)
        cv2.fillConvexPoly(img, np.round(uv).astype(np.int32), colour)


def _paint_bodies(img: np.ndarray, K: np.ndarray, r: RenderResult, rng: np.random.Generator) -> None:
    """Paint the rendered bodies into ``img`` (H, W, 3) float32: per body a skin, shirt, trousers and shoe
    colour by height within its projected box, Lambert-shaded by one light from the normals of the depth map
    (n proportional to (fx dz/du, fy dz/dv, -z)), darker along silhouette and occlusion edges."""
    p = len(r.visible_pixels)
    skin = np.array(SKIN, np.float32)[rng.integers(len(SKIN), size=p)]
    clothes = rng.uniform(20, 235, (p, 2, 3)).astype(np.float32)
    shoes = rng.uniform(10, 70, (p, 3)).astype(np.float32)
    light = np.array([rng.uniform(-0.6, 0.6), rng.uniform(-1.0, -0.2), -1.0])
    light /= np.linalg.norm(light)
    vis = r.bbox_visible
    if not np.isfinite(vis).any():
        return
    x0, y0 = int(np.nanmin(vis[:, 0])), int(np.nanmin(vis[:, 1]))
    vv, uu = np.nonzero(r.instance[y0:int(np.nanmax(vis[:, 3])), x0:int(np.nanmax(vis[:, 2]))])
    vv, uu = vv + y0, uu + x0
    ip, zp = np.pad(r.instance, 1), np.pad(r.depth, 1)  # padded: pixel (v, u) is (v + 1, u + 1)
    body, z = ip[vv + 1, uu + 1], zp[vv + 1, uu + 1]

    def slope(dv: int, du: int) -> tuple[np.ndarray, np.ndarray]:
        """dz per pixel along (dv, du): central where both neighbours are of the same body, else one-sided, else
        0; and where both are."""
        za, zb = zp[vv + 1 - dv, uu + 1 - du], zp[vv + 1 + dv, uu + 1 + du]
        ok_a, ok_b = ip[vv + 1 - dv, uu + 1 - du] == body, ip[vv + 1 + dv, uu + 1 + du] == body
        g = np.where(ok_a & ok_b, (zb - za) * 0.5, np.where(ok_b, zb - z, np.where(ok_a, z - za, 0.0)))
        return g.astype(np.float32), ok_a & ok_b

    zu, in_u = slope(0, 1)
    zv, in_v = slope(1, 0)
    nx, ny = np.float32(K[0, 0]) * zu, np.float32(K[1, 1]) * zv
    lam = (nx * light[0] + ny * light[1] - z * light[2]) / np.sqrt(nx * nx + ny * ny + z * z)
    shade = (0.35 + 0.65 * np.clip(lam, 0, 1)) * np.where(in_u & in_v, 1.0, 0.7)
    # colour by height t within the body's projected box: head (skin), shirt, trousers, shoes
    k = body.astype(np.int64) - 1
    box = np.where(np.isfinite(r.bbox_body), r.bbox_body, r.bbox_visible)
    t = (vv + 0.5 - box[k, 1]) / np.maximum(box[k, 3] - box[k, 1], 1.0)
    parts = np.stack([skin, clothes[:, 0], clothes[:, 1], shoes], 1)  # (P, 4, 3)
    img[vv, uu] = parts[k, np.digitize(t, (0.13, 0.5, 0.94))] * shade[:, None].astype(np.float32)


def scene_image(cam: reader.Camera, K: np.ndarray, r: RenderResult, rng: np.random.Generator) -> np.ndarray:
    """(H, W, 3) uint8 RGB image of a scene from its z-buffer render ``r`` (depth and instance maps (H, W), boxes
    (P, 4)) under ``cam`` with intrinsics ``K`` (see the module docstring)."""
    h, w = r.depth.shape
    img = _background(cam, K, (h, w), rng)
    _clutter(img, cam, K, rng)
    _paint_bodies(img, K, r, rng)
    return cv2.GaussianBlur(cv2.convertScaleAbs(img), (3, 3), 0.7)  # convertScaleAbs: round, saturate to uint8


def readme(num_images: int, seed: int) -> str:
    """The README.txt of a generated set: what it is, and its N and S."""
    return (f"pmmd's generated AGORA-format set (pmmd.converters.agora.scenes): {num_images} images of scenes drawn "
            f"from seed {seed}\n(pmmd-prepare agora --sample --images {num_images} --seed {seed}): AGORA's release "
            "layout with stand-in bodies\n(pmmd's stand-in body model, NOT SMPL). Not AGORA data; for benchmarks, "
            "trying pmmd out and tests.\n")


def write_scenes(folder: str | os.PathLike, num_images: int, seed: int,
                 images_per_dataframe: int = IMAGES_PER_DATAFRAME) -> Path:
    """Write ``num_images`` (>= 1) scenes drawn from ``seed`` (>= 0) under ``folder`` in AGORA's release layout
    (the module docstring); returns ``folder``. Dataframes, images and fits an earlier write left in ``folder``
    are removed first, so a smaller set leaves none of a larger one behind. Runs with one thread
    (:data:`pmmd.threads.WORKER_THREADS`): a torch forward's float results depend on its thread count, so more
    would make the bytes depend on the machine's cores."""
    if num_images < 1 or seed < 0:
        raise ValueError(f"a generated set needs num_images >= 1 and seed >= 0, got {num_images} and {seed}")
    with process_threads(WORKER_THREADS):
        return _write_scenes(Path(folder), num_images, seed, images_per_dataframe)


def _write_scenes(root: Path, num_images: int, seed: int, images_per_dataframe: int) -> Path:
    for old in (root / "camera_dataframe_smpl", root / "images" / SPLIT, root / "smpl_gt"):
        shutil.rmtree(old, ignore_errors=True)
    adult, kid_model = start_release(root)
    rng = np.random.default_rng(seed)
    first = int(rng.integers(len(FEATURES)))
    rows: list[dict] = []
    for img in range(num_images):
        stem, cam_vals, cam, people = draw_scene(rng, img, FEATURES[(first + img) % len(FEATURES)])
        cols, _, r = _image_bodies(root, img, cam, people, rng, adult, kid_model)
        image = scene_image(cam, reader.intrinsics(cam, reader.SIZE_720), r, rng)
        cv2.imwrite(str(root / "images" / SPLIT / (stem + reader.SUFFIX_720)), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
        rows.append(dict(imgPath=stem + ".png", **cam_vals, **cols))
        if len(rows) == images_per_dataframe or img == num_images - 1:
            _write_dataframe(root, img // images_per_dataframe, rows)
            rows = []
    (root / "README.txt").write_text(readme(num_images, seed))
    return root
