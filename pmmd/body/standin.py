"""pmmd's stand-in body model: a deterministic, SMPL-format humanoid for tests and the built-in sample.

It is NOT SMPL and must never be mistaken for it. It has SMPL's file format and array shapes
(6890 vertices, 13776 faces of one closed genus-0 surface, the 24-joint kinematic tree, 10 shape
directions, 207 pose correctives, LBS weights, a sparse ``J_regressor``) and puts smplx's landmark
vertex ids (nose, eyes, ears, toes, heels, fingertips) on the matching body parts, so smplx and
every pmmd layer run on it unchanged. Everything produced with it is labelled as such
(:data:`STANDIN_NAME` in the model metadata and in every manifest).

The body is built from tubes along a designed skeleton (torso-neck-head, two legs split from the
torso's bottom ring, two arms attached to holes in the torso side), Taubin-smoothed, and brought to
exactly 6890 vertices by longest-edge splits; the topology is computed once and shared by the
neutral, male, female and kid templates.
"""

from __future__ import annotations

import functools
import os
import pickle
from pathlib import Path

import numpy as np
import scipy.sparse

from pmmd.cache import cache_dir
from pmmd.io import atomic_folder, atomic_open, sha256_file, write_text

STANDIN_NAME = "pmmd stand-in body model (NOT SMPL)"
STANDIN_VERSION = 1
NUM_VERTS = 6890
NUM_FACES = 13776
PARENTS = np.array([-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21])
JOINT_NAMES = (
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2", "left_ankle",
    "right_ankle", "spine3", "left_foot", "right_foot", "neck", "left_collar", "right_collar", "head",
    "left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist",
    "left_hand", "right_hand",
)
# smplx's landmark vertex ids (smplx.vertex_ids['smplh']); the stand-in places these on its body.
LANDMARK_IDS = {
    "nose": 332, "reye": 6260, "leye": 2800, "rear": 4071, "lear": 583,
    "rthumb": 6191, "rindex": 5782, "rmiddle": 5905, "rring": 6016, "rpinky": 6133,
    "lthumb": 2746, "lindex": 2319, "lmiddle": 2445, "lring": 2556, "lpinky": 2673,
    "LBigToe": 3216, "LSmallToe": 3226, "LHeel": 3387, "RBigToe": 6617, "RSmallToe": 6624, "RHeel": 6787,
}

# Torso-neck-head profile: height y -> half-width along x (a), half-depth along z (b), centre z.
_TORSO_Y = [-0.36, -0.30, -0.22, -0.10, 0.02, 0.14, 0.20, 0.24, 0.27, 0.30, 0.34, 0.37, 0.42, 0.48, 0.54, 0.58, 0.605]
_TORSO_A = [0.150, 0.165, 0.160, 0.140, 0.140, 0.160, 0.170, 0.165, 0.120, 0.058, 0.055, 0.068, 0.080, 0.082, 0.072, 0.045, 0.012]
_TORSO_B = [0.100, 0.110, 0.105, 0.095, 0.100, 0.110, 0.105, 0.090, 0.070, 0.055, 0.055, 0.082, 0.097, 0.100, 0.088, 0.055, 0.012]
_TORSO_CZ = [0.0, 0.0, 0.0, -0.01, 0.0, 0.0, -0.01, -0.015, -0.015, -0.01, 0.0, 0.01, 0.015, 0.015, 0.01, 0.01, 0.01]
_TORSO_SEG = 32
_TORSO_STEP = 0.0121
# Left leg path (x mirrored for the right) and its radii (along frame e1 ~ x, e2 ~ z).
_LEG_PATH = [(0.078, -0.365, 0.0), (0.092, -0.45, 0.0), (0.10, -0.70, 0.0), (0.09, -1.07, -0.02),
             (0.095, -1.12, 0.0), (0.11, -1.145, 0.07), (0.115, -1.155, 0.165)]
_LEG_R1 = [0.075, 0.078, 0.050, 0.034, 0.042, 0.046, 0.034]
_LEG_R2 = [0.095, 0.080, 0.052, 0.040, 0.050, 0.026, 0.020]
_LEG_SEG = 20
_LEG_STEP = 0.0185
# Left arm path and radii (frame e1 ~ y, e2 ~ z).
_ARM_PATH = [(0.150, 0.207, -0.012), (0.19, 0.22, -0.02), (0.43, 0.215, -0.035), (0.69, 0.22, -0.045),
             (0.77, 0.215, -0.05), (0.875, 0.21, -0.05)]
_ARM_R1 = [0.045, 0.050, 0.042, 0.028, 0.016, 0.010]
_ARM_R2 = [0.050, 0.052, 0.045, 0.034, 0.048, 0.040]
_HOLE_ROWS = 6  # torso ring cells of the arm hole (height) ...
_HOLE_COLS = 4  # ... and angular cells; loop = 2 * (rows + cols) = 20 = arm segments
_ARM_SEG = 2 * (_HOLE_ROWS + _HOLE_COLS)

# Designed rest joints (neutral), metres, SMPL axes: +x = the body's left, +y up, +z forward.
_JOINTS = np.array([
    (0, -0.22, 0.0), (0.085, -0.32, 0.0), (-0.085, -0.32, 0.0), (0, -0.11, -0.01), (0.10, -0.70, 0.0),
    (-0.10, -0.70, 0.0), (0, 0.02, 0.0), (0.09, -1.07, -0.02), (-0.09, -1.07, -0.02), (0, 0.07, 0.0),
    (0.11, -1.145, 0.07), (-0.11, -1.145, 0.07), (0, 0.29, -0.01), (0.08, 0.20, -0.01), (-0.08, 0.20, -0.01),
    (0, 0.38, 0.02), (0.19, 0.22, -0.02), (-0.19, 0.22, -0.02), (0.43, 0.215, -0.035), (-0.43, 0.215, -0.035),
    (0.69, 0.22, -0.045), (-0.69, 0.22, -0.045), (0.77, 0.215, -0.05), (-0.77, 0.215, -0.05),
])


class _Builder:
    """Vertices (positions + labels), faces and named vertex sets of the base tube mesh."""

    def __init__(self) -> None:
        self.pos: list[np.ndarray] = []
        self.part: list[int] = []  # 0 torso/head, 1 left leg, 2 right leg, 3 left arm, 4 right arm
        self.faces: list[tuple[int, int, int]] = []
        self.sets: dict[str, list[int]] = {}
        self.arm_rings = 0

    def add(self, p: np.ndarray, part: int) -> int:
        self.pos.append(np.asarray(p, float))
        self.part.append(part)
        return len(self.pos) - 1

    def quad(self, a: int, b: int, c: int, d: int) -> None:
        self.faces += [(a, b, c), (a, c, d)]


def _interp(path: list, values: list, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Points evenly spaced by arc length along a polyline and the interpolated per-point values."""
    path = np.asarray(path, float)
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    t = np.linspace(0.0, s[-1], n)
    pts = np.stack([np.interp(t, s, path[:, i]) for i in range(3)], 1)
    vals = np.stack([np.interp(t, s, np.asarray(v, float)) for v in values], 1)
    return pts, vals


def _frames(pts: np.ndarray, ref: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rotation-minimising frames (tangent, e1, e2) along a polyline; e1 starts closest to ``ref``."""
    tan = np.gradient(pts, axis=0)
    tan /= np.linalg.norm(tan, axis=1, keepdims=True)
    e1 = np.zeros_like(pts)
    v = ref - tan[0] * (ref @ tan[0])
    e1[0] = v / np.linalg.norm(v)
    for i in range(1, len(pts)):
        v = e1[i - 1] - tan[i] * (e1[i - 1] @ tan[i])
        e1[i] = v / np.linalg.norm(v)
    return tan, e1, np.cross(tan, e1)


def _tube(b: _Builder, loop: list[int], path: list, radii: tuple[list, list], step: float, part: int,
          ref: np.ndarray, rings: int | None = None) -> list[list[int]]:
    """Grow a tube from an existing vertex loop along ``path``; closes it with a pole. Returns rings."""
    start = np.mean([b.pos[i] for i in loop], axis=0)
    path = [tuple(start)] + list(path[1:])
    length = sum(np.linalg.norm(np.subtract(path[i + 1], path[i])) for i in range(len(path) - 1))
    n = rings if rings is not None else max(3, int(round(length / step)) + 1)
    pts, r = _interp(path, list(radii), n)
    tan, e1, e2 = _frames(pts, ref)
    loop_rel = np.array([b.pos[i] for i in loop]) - pts[0]
    phi0 = np.unwrap(np.arctan2(loop_rel @ e2[0], loop_rel @ e1[0]))
    if phi0[-1] < phi0[0]:  # walk the loop with increasing angle
        phi0 = -phi0
        flip = True
    else:
        flip = False
    uniform = phi0[0] + 2 * np.pi * np.arange(len(loop)) / len(loop)
    out = [list(loop)]
    for j in range(1, n - 1):
        w = min(1.0, j / 3.0)
        phi = (1 - w) * phi0 + w * uniform
        phi = -phi if flip else phi
        ring = [b.add(pts[j] + r[j, 0] * np.cos(p) * e1[j] + r[j, 1] * np.sin(p) * e2[j], part) for p in phi]
        out.append(ring)
    for r0, r1 in zip(out[:-1], out[1:]):
        m = len(r0)
        for k in range(m):
            b.quad(r0[k], r0[(k + 1) % m], r1[(k + 1) % m], r1[k])
    pole = b.add(pts[-1], part)
    last = out[-1]
    for k in range(len(last)):
        b.faces.append((last[k], last[(k + 1) % len(last)], pole))
    out.append([pole])
    return out


def _base_mesh(arm_rings: int | None = None) -> _Builder:
    b = _Builder()
    n_rings = int(round((_TORSO_Y[-2] - _TORSO_Y[0]) / _TORSO_STEP)) + 1
    ys = np.linspace(_TORSO_Y[0], _TORSO_Y[-2], n_rings)
    theta = 2 * np.pi * np.arange(_TORSO_SEG) / _TORSO_SEG
    torso = []
    for y in ys:
        a, bb, cz = (np.interp(y, _TORSO_Y, v) for v in (_TORSO_A, _TORSO_B, _TORSO_CZ))
        nose = 0.022 * np.exp(-((theta - np.pi / 2) ** 2) / 0.03 - (y - 0.445) ** 2 / 0.0006)
        torso.append([b.add((a * np.cos(t), y, cz + (bb + dn) * np.sin(t)), 0) for t, dn in zip(theta, nose)])
    # arm holes: rows of torso cells around the shoulder height, columns around theta = 0 (left) / pi
    r0 = int(np.argmin(np.abs(ys - 0.212))) - _HOLE_ROWS // 2
    holes = []
    for centre in (0, _TORSO_SEG // 2):
        ks = [(centre + d) % _TORSO_SEG for d in range(-_HOLE_COLS // 2, _HOLE_COLS // 2 + 1)]
        rows = list(range(r0, r0 + _HOLE_ROWS + 1))
        loop = [torso[rows[0]][k] for k in ks] + [torso[r][ks[-1]] for r in rows[1:]]
        loop += [torso[rows[-1]][k] for k in ks[-2::-1]] + [torso[r][ks[0]] for r in rows[-2:0:-1]]
        holes.append((set((r, k) for r in rows[:-1] for k in ks[:-1]), loop))
    skip = holes[0][0] | holes[1][0]
    for i in range(n_rings - 1):
        for k in range(_TORSO_SEG):
            if (i, k) not in skip:
                k1 = (k + 1) % _TORSO_SEG
                b.quad(torso[i][k], torso[i + 1][k], torso[i + 1][k1], torso[i][k1])
    top = b.add((0.0, _TORSO_Y[-1], _TORSO_CZ[-1]), 0)
    for k in range(_TORSO_SEG):
        b.faces.append((torso[-1][k], top, torso[-1][(k + 1) % _TORSO_SEG]))
    # crotch bridge from the front-middle to the back-middle vertex of the bottom ring
    y0, bb0 = _TORSO_Y[0], _TORSO_B[0]
    chain = [b.add((0.0, y0 - 0.02, bb0 * z), 0) for z in (0.5, 0.0, -0.5)]
    front, back = _TORSO_SEG // 4, 3 * _TORSO_SEG // 4
    left_loop = [torso[0][k % _TORSO_SEG] for k in range(back, _TORSO_SEG + front + 1)] + chain
    right_loop = [torso[0][k] for k in range(front, back + 1)] + chain[::-1]
    legs, arms = [], []
    for side, loop in ((1, left_loop), (-1, right_loop)):
        path = [(side * x, y, z) for x, y, z in _LEG_PATH]
        legs.append(_tube(b, loop, path, (_LEG_R1, _LEG_R2), _LEG_STEP, 1 if side > 0 else 2, np.array([1.0, 0, 0])))
    for side, (_, loop) in zip((1, -1), holes):
        path = [(side * x, y, z) for x, y, z in _ARM_PATH]
        arms.append(_tube(b, loop, path, (_ARM_R1, _ARM_R2), 0.0145, 3 if side > 0 else 4,
                          np.array([0, 1.0, 0]), rings=arm_rings))
    removed = {torso[r][k] for cells, _ in holes for r, k in cells} - {v for _, loop in holes for v in loop}
    b.sets = {"removed": sorted(removed)}
    b.arm_rings = len(arms[0])  # rings of each arm tube, its first loop and pole included
    _joint_sets(b, torso, ys, legs, arms, chain)
    return b


def _ring_near(rings: list[list[int]], pos: list[np.ndarray], target: np.ndarray) -> list[int]:
    d = [np.linalg.norm(np.mean([pos[i] for i in r], 0) - target) for r in rings]
    return rings[int(np.argmin(d))]


def _joint_sets(b: _Builder, torso, ys, legs, arms, chain) -> None:
    """Vertex sets whose centroids regress the 24 joints (uniform weights)."""
    ring = lambda y: torso[int(np.argmin(np.abs(ys - y)))]  # noqa: E731
    half = lambda r, side: [v for v in r if b.pos[v][0] * side > 0.02]  # noqa: E731
    sets = {
        0: ring(-0.22), 3: ring(-0.11), 6: ring(0.02), 9: ring(0.07), 12: ring(0.29), 15: ring(0.39),
        1: half(ring(-0.32), 1), 2: half(ring(-0.32), -1), 13: half(ring(0.19), 1), 14: half(ring(0.19), -1),
    }
    for side, leg in ((1, legs[0]), (-1, legs[1])):
        for j in ((4, 7, 10) if side > 0 else (5, 8, 11)):
            sets[j] = _ring_near(leg[1:-1], b.pos, _JOINTS[j])
    for side, arm in ((1, arms[0]), (-1, arms[1])):
        for j in ((16, 18, 20, 22) if side > 0 else (17, 19, 21, 23)):
            sets[j] = _ring_near(arm[1:-1], b.pos, _JOINTS[j])
    b.sets.update({f"joint{j}": v for j, v in sets.items()})
    # landmarks: (name, vertex) chosen from construction rings so every template shares them
    head_front = ring(0.445)
    eye_ring, ear_ring = ring(0.475), ring(0.455)
    q = _TORSO_SEG // 4
    marks = {"nose": head_front[q], "leye": eye_ring[q - 2], "reye": eye_ring[q + 2], "lear": ear_ring[0],
             "rear": ear_ring[2 * q]}
    for side, leg in (("L", legs[0]), ("R", legs[1])):
        tip, heel_ring = leg[-2], _ring_near(leg[1:-1], b.pos, np.array([0, -1.12, 0.0]))
        sx = 1 if side == "L" else -1
        marks[side + "BigToe"] = min(tip, key=lambda v: b.pos[v][0] * sx)
        marks[side + "SmallToe"] = max(tip, key=lambda v: b.pos[v][0] * sx)
        marks[side + "Heel"] = min(heel_ring, key=lambda v: b.pos[v][2] + b.pos[v][1])
    for side, arm in (("l", arms[0]), ("r", arms[1])):
        tip = sorted(arm[-2], key=lambda v: -b.pos[v][2])  # hand's last ring, front (+z) first
        picks = [tip[0], tip[len(tip) // 8], tip[len(tip) // 4], tip[3 * len(tip) // 8], tip[len(tip) // 2]]
        for name, v in zip(("thumb", "index", "middle", "ring", "pinky"), picks):
            marks[side + name] = v
    b.sets.update({"mark:" + k: [v] for k, v in marks.items()})


def _segment_dist(p: np.ndarray, a: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    ab = c - a
    t = np.clip(((p - a) @ ab) / max(ab @ ab, 1e-12), 0.0, 1.0)
    proj = a + t[:, None] * ab
    return np.linalg.norm(p - proj, axis=1), proj


# bones: joint -> segment end (its child, or a tip point for end joints)
_ALLOWED = {0: [0, 3, 6, 9, 12, 15, 13, 14, 1, 2], 1: [0, 1, 4, 7, 10], 2: [0, 2, 5, 8, 11],
            3: [9, 13, 16, 18, 20, 22], 4: [9, 14, 17, 19, 21, 23]}


def _bone_end(joints: np.ndarray, j: int) -> np.ndarray:
    child = {0: 3, 3: 6, 6: 9, 9: 12, 12: 15, 1: 4, 2: 5, 4: 7, 5: 8, 7: 10, 8: 11, 13: 16, 14: 17, 16: 18,
             17: 19, 18: 20, 19: 21, 20: 22, 21: 23}
    if j in child:
        return joints[child[j]]
    tips = {15: (0, 0.2, 0), 10: (0, -0.01, 0.09), 11: (0, -0.01, 0.09), 22: (0.1, 0, 0), 23: (-0.1, 0, 0)}
    return joints[j] + np.array(tips[j])


def _lbs_weights(v: np.ndarray, part: np.ndarray, joints: np.ndarray, tau: float = 0.018):
    w = np.zeros((len(v), 24))
    axis = np.zeros_like(v)
    for p, allowed in _ALLOWED.items():
        idx = np.where(part == p)[0]
        d, proj = zip(*(_segment_dist(v[idx], joints[j], _bone_end(joints, j)) for j in allowed))
        d = np.stack(d, 1)
        e = np.exp(-(d - d.min(1, keepdims=True)) / tau)
        e[e < np.sort(e, 1)[:, -4:-3]] = 0.0  # keep the four strongest
        e /= e.sum(1, keepdims=True)
        w[idx[:, None], np.array(allowed)[None]] = e
        axis[idx] = np.einsum("nb,bnk->nk", e, np.stack(proj, 0))
    return w.astype(np.float64), axis


def _shape_dirs(v: np.ndarray, part: np.ndarray, axis: np.ndarray, joints: np.ndarray) -> np.ndarray:
    """Ten shape directions (per unit beta) that change stature, girth and proportions plausibly."""
    d = np.zeros((len(v), 3, 10))
    x, y, z = v.T
    hip_y, foot_y = joints[1, 1], -1.16
    legs, arms, torso = np.isin(part, (1, 2)), np.isin(part, (3, 4)), part == 0
    head = torso & (y > 0.30)
    sx = np.sign(x)
    d[:, :, 0] = np.stack([0.02 * x, 0.035 * (y - joints[0, 1]), 0.02 * z], 1)  # overall size
    d[:, :, 1] = 0.12 * (v - axis) * (~head)[:, None]  # girth
    below = np.clip((hip_y - y) / (hip_y - foot_y), 0, 1)
    d[:, 1, 2] = np.where(y < hip_y, -0.04 * below, 0.0)  # leg length
    up = np.clip((y - 0.05) / 0.2, 0, 1)
    d[:, 0, 3] = np.where(arms, 0.02 * sx, torso * 0.12 * x * up)  # shoulder width
    belly = np.exp(-((y + 0.05) ** 2) / 0.01) * np.clip(z / 0.1, 0, 1) * torso
    d[:, 2, 4] = 0.035 * belly  # belly
    hips = np.exp(-((y + 0.30) ** 2) / 0.012)
    d[:, 0, 5] = 0.15 * x * hips * (torso | legs)  # hip width
    armlen = np.clip((np.abs(x) - 0.19) / 0.6, 0, 1)
    d[:, 0, 6] = 0.03 * sx * armlen * arms  # arm length
    hc = joints[15] + np.array([0, 0.07, 0])
    d[:, :, 7] = 0.08 * (v - hc) * head[:, None]  # head size
    d[:, 1, 8] = np.where(y > -0.1, 0.02, 0.0) * (~legs)  # torso length
    chest = np.exp(-((y - 0.12) ** 2) / 0.01) * torso
    d[:, 2, 9] = 0.12 * z * chest  # chest depth
    return d


def _pose_dirs(v: np.ndarray, weights: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Small deterministic pose correctives: bulges along the normal near each rotated joint."""
    coef = np.array([0.5, -0.3, 0.2, 0.3, -0.4, 0.1, -0.2, 0.25, 0.45]) * 0.004
    pd = np.zeros((len(v), 3, 207))
    for j in range(1, 24):
        for m in range(9):
            pd[:, :, 9 * (j - 1) + m] = coef[m] * weights[:, j : j + 1] * normals
    return pd


def _split_edges(faces: np.ndarray, pos: np.ndarray, n: int, plan: list | None = None):
    """Split ``n`` longest edges (or replay ``plan``): each split adds one vertex and two faces."""
    faces = faces.copy()
    pos = list(pos)
    done = []
    for i in range(n):
        if plan is None:
            e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
            e = np.sort(e, 1)
            p = np.asarray(pos)
            ln = np.linalg.norm(p[e[:, 0]] - p[e[:, 1]], axis=1)
            a, c = (int(t) for t in e[int(np.argmax(ln))])
        else:
            a, c = plan[i]
        done.append((a, c))
        m = len(pos)
        pos.append((np.asarray(pos[a]) + np.asarray(pos[c])) / 2)
        hit = np.where((faces == a).any(1) & (faces == c).any(1))[0]
        assert len(hit) == 2, "edge split on a non-manifold edge"
        new = []
        for fi in hit:
            f = list(faces[fi])
            while not ({f[0], f[1]} == {a, c}):
                f = f[1:] + f[:1]
            new.append((fi, [f[0], m, f[2]], [m, f[1], f[2]]))
        for fi, f1, f2 in new:
            faces[fi] = f1
            faces = np.vstack([faces, [f2]])
    return faces, np.asarray(pos), done


def _smooth(pos: np.ndarray, faces: np.ndarray) -> np.ndarray:
    import trimesh  # here, not at import: loading a body model (every converter worker) needs no trimesh

    mesh = trimesh.Trimesh(pos.copy(), faces, process=False)
    trimesh.smoothing.filter_taubin(mesh, lamb=0.5, nu=-0.53, iterations=8)
    return np.asarray(mesh.vertices)


@functools.lru_cache(maxsize=1)
def _neutral_mesh() -> dict:
    """The neutral stand-in surface: positions, faces, part labels and named vertex sets (final ids)."""
    import trimesh

    b = _base_mesh()
    nv = len(b.pos) - len(b.sets["removed"])
    arm_rings = b.arm_rings + (NUM_VERTS - nv) // (2 * _ARM_SEG)  # at most NUM_VERTS vertices
    b = _base_mesh(arm_rings)
    keep = np.setdiff1d(np.arange(len(b.pos)), b.sets["removed"])
    remap = -np.ones(len(b.pos), int)
    remap[keep] = np.arange(len(keep))
    faces = remap[np.asarray(b.faces)]
    mesh = trimesh.Trimesh(np.asarray(b.pos)[keep], faces, process=False)
    trimesh.repair.fix_winding(mesh)
    trimesh.repair.fix_inversion(mesh)
    pos = _smooth(np.asarray(mesh.vertices), np.asarray(mesh.faces))
    faces, pos, plan = _split_edges(np.asarray(mesh.faces), pos, NUM_VERTS - len(keep))
    part = np.concatenate([np.asarray(b.part)[keep], np.zeros(len(plan), int)])
    for i, (a, _) in enumerate(plan):  # a split vertex belongs to the part of its edge's first end
        part[len(keep) + i] = part[a]
    sets = {k: remap[np.asarray(v)] for k, v in b.sets.items() if k != "removed"}
    sets = {k: v[v >= 0] for k, v in sets.items()}  # rings crossing an arm hole lose its removed vertices
    # permutation placing each landmark on smplx's landmark vertex id
    order = np.arange(NUM_VERTS)  # order[new id] = old id
    for name, vid in LANDMARK_IDS.items():
        i = int(np.where(order == sets["mark:" + name][0])[0][0])
        order[i], order[vid] = order[vid], order[i]
    new_id = np.argsort(order)
    return {"v": pos[order], "faces": new_id[faces], "part": part[order],
            "sets": {k: new_id[v] for k, v in sets.items()}}


def _model_arrays(v: np.ndarray) -> dict:
    """SMPL-format arrays for a template ``v`` on the shared stand-in topology."""
    import trimesh

    m = _neutral_mesh()
    faces, part, sets = m["faces"], m["part"], m["sets"]
    jreg = scipy.sparse.lil_matrix((24, NUM_VERTS))
    for j in range(24):
        ids = sets[f"joint{j}"]
        jreg[j, ids] = 1.0 / len(ids)
    jreg = jreg.tocsc()
    joints = np.asarray(jreg @ v)
    weights, axis = _lbs_weights(v, part, joints)
    normals = trimesh.Trimesh(v, faces, process=False).vertex_normals
    return {
        "v_template": v.astype(np.float64),
        "shapedirs": _shape_dirs(v, part, axis, joints),
        "posedirs": _pose_dirs(v, weights, normals),
        "J_regressor": jreg,
        "J": joints,
        "weights": weights,
        "kintree_table": np.stack([np.where(PARENTS < 0, 4294967295, PARENTS), np.arange(24)]).astype(np.int64),
        "f": faces.astype(np.uint32),
        "bs_style": "lbs",
        "bs_type": "lrotmin",
    }


_GENDER_BETAS = {  # the gendered templates are the neutral one moved along its own shape directions
    "neutral": np.zeros(10),
    "male": np.array([1.0, 0.4, 0.3, 1.3, 0.0, -0.6, 0.4, 0.1, 0.3, 0.5]),
    "female": np.array([-1.5, -0.3, -0.2, -1.2, 0.0, 1.4, -0.5, -0.2, -0.3, 0.4]),
}


@functools.lru_cache(maxsize=4)
def standin_arrays(gender: str = "neutral") -> dict:
    """The stand-in model of ``gender`` ('neutral', 'male', 'female') as SMPL pickle contents."""
    if gender not in _GENDER_BETAS:
        raise ValueError(f"unknown gender {gender!r}; expected one of {sorted(_GENDER_BETAS)}")
    v = _neutral_mesh()["v"]
    if gender != "neutral":
        v = v + standin_arrays("neutral")["shapedirs"] @ _GENDER_BETAS[gender]
    out = _model_arrays(v)
    out["pmmd_standin"] = {"name": STANDIN_NAME, "version": STANDIN_VERSION, "gender": gender,
                           "note": "generated by pmmd.body.standin; not the SMPL model and not derived from it"}
    return out


def standin_kid_template() -> np.ndarray:
    """A child-proportioned template (about 1.1 m, larger head) on the stand-in topology, like
    ``smpl_kid_template.npy`` (6890 x 3 float)."""
    m = _neutral_mesh()
    v = m["v"].copy()
    head = (m["part"] == 0) & (v[:, 1] > 0.30)
    hc = np.array([0.0, 0.45, 0.02])
    v[head] = hc + (v[head] - hc) * 1.25
    v *= np.array([0.62, 0.64, 0.66])
    return v.astype(np.float64)


FILE_NAMES = {"neutral": "SMPL_NEUTRAL.pkl", "male": "SMPL_MALE.pkl", "female": "SMPL_FEMALE.pkl"}
KID_TEMPLATE_NAME = "smpl_kid_template.npy"


def write_standin(directory: str | os.PathLike) -> Path:
    """Write the stand-in as ``SMPL_{NEUTRAL,MALE,FEMALE}.pkl`` + ``smpl_kid_template.npy`` (smplx layout)."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    for gender, name in FILE_NAMES.items():
        with atomic_open(d / name, "wb") as f:
            pickle.dump(standin_arrays(gender), f, protocol=2)
    with atomic_open(d / KID_TEMPLATE_NAME, "wb") as f:
        np.save(f, standin_kid_template())
    write_text(
        d / "README.txt",
        f"{STANDIN_NAME}\nGenerated by pmmd (pmmd.body.standin, version {STANDIN_VERSION}) for tests and the\n"
        "built-in sample. It has SMPL's file format and array shapes but is NOT the SMPL body model.\n"
    )
    return d


def standin_dir() -> Path:
    """A cached folder holding the stand-in files, created on first use (``PMMD_CACHE`` or ~/.cache/pmmd) and
    published whole, so processes starting at once never read a half-written one."""
    root = cache_dir()
    code = sha256_file(__file__)[:10]  # regenerate when the generator changes
    d = root / f"standin-v{STANDIN_VERSION}-{code}"
    if not all((d / n).exists() for n in list(FILE_NAMES.values()) + [KID_TEMPLATE_NAME]):
        if d.exists():  # files removed from the cache folder: write them again in place
            write_standin(d)
        else:
            root.mkdir(parents=True, exist_ok=True)
            try:
                with atomic_folder(d) as tmp:
                    write_standin(tmp)
            except FileExistsError:  # another process published it first
                pass
    return d
