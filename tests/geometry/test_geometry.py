import cv2
import numpy as np
import pytest
import torch

from pmmd.geometry import (axis_angle_to_matrix, crop_K, flip_K, from_canonical_focal, intrinsics_from_mm, pad_K,
                           project, resize_K, rigid_transform_smpl, scale_K, to_canonical_focal, whole_body_box)


def _random_rotation(rng):
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    return axis_angle_to_matrix(q[:3] / np.linalg.norm(q[:3]) * 2 * np.arccos(abs(q[3])))


def test_agora_focal_examples():
    for f, w, fx in ((28, 3840, 2986.6667), (28, 1280, 995.5556), (50, 3840, 5333.3333), (18, 1280, 640.0)):
        K = intrinsics_from_mm(f, (36.0, 20.25), (w * 9 // 16, w))
        assert K[0, 0] == pytest.approx(fx, abs=1e-3) and K[1, 1] == pytest.approx(fx, abs=1e-3)
        assert K[0, 2] == w / 2 and K[1, 2] == w * 9 // 32


@pytest.mark.parametrize("seed", range(5))
def test_world_to_camera_smpl_moves_every_vertex_rigidly(standin_model, seed):
    rng = np.random.default_rng(seed)
    n = 4
    betas = rng.normal(size=(n, 11)) * 1.5
    betas[:, 10] = rng.uniform(0, 1, n)
    go, bp, tr = rng.normal(size=(n, 3)), 0.4 * rng.normal(size=(n, 69)), rng.normal(size=(n, 3)) * 3
    R, t = _random_rotation(rng), rng.normal(size=3) * 5
    t64 = lambda x: torch.as_tensor(x, dtype=torch.float64)  # noqa: E731
    bm = standin_model.double()  # in place: the session's model goes back to float32 whatever happens here
    try:
        world = bm(betas=t64(betas), global_orient=t64(go), body_pose=t64(bp), transl=t64(tr))
        j0 = bm.rest_pelvis(t64(betas)).numpy()
        go_c, tr_c, pelvis_c = rigid_transform_smpl(go, tr, j0, R, t)
        cam = bm(betas=t64(betas), global_orient=t64(go_c), body_pose=t64(bp), transl=t64(tr_c))
        # the classic bug, transl_c = R transl + t, is visibly wrong
        naive = bm(betas=t64(betas), global_orient=t64(go_c), body_pose=t64(bp), transl=t64(tr @ R.T + t))
    finally:
        standin_model.float()
    expected = world["vertices"].numpy() @ R.T + t
    assert np.abs(cam["vertices"].numpy() - expected).max() < 1e-5
    np.testing.assert_allclose(pelvis_c, world["pelvis"].numpy() @ R.T + t, atol=1e-9)
    np.testing.assert_allclose(cam["pelvis"].numpy(), pelvis_c, atol=1e-9)
    assert np.abs(naive["vertices"].numpy() - expected).max() > 1e-2


def _blob(h, w, u, v, sigma=6.0):
    yy, xx = np.mgrid[0:h, 0:w] + 0.5  # pixel centres in the corner convention
    return np.exp(-((xx - u) ** 2 + (yy - v) ** 2) / (2 * sigma**2))


def _centroid(img):
    yy, xx = np.mgrid[0 : img.shape[0], 0 : img.shape[1]] + 0.5
    return np.array([(img * xx).sum() / img.sum(), (img * yy).sum() / img.sum()])


@pytest.mark.parametrize("interp", [cv2.INTER_AREA, cv2.INTER_LINEAR])
def test_resize_K_matches_cv2_resize(interp):
    h, w = 360, 480
    X = np.array([0.31, -0.22, 2.0])
    K = intrinsics_from_mm(28, (36, 27), (h, w))
    u, v = project(X, K)
    img = _blob(h, w, u, v, sigma=9.0)
    for nh, nw in ((120, 160), (540, 720)):
        K2 = resize_K(K, (h, w), (nh, nw))
        small = cv2.resize(img, (nw, nh), interpolation=interp)
        np.testing.assert_allclose(_centroid(small), project(X, K2), atol=0.02)


def test_crop_pad_flip_K():
    rng = np.random.default_rng(0)
    K = np.array([[800.0, 0, 330.5], [0, 810.0, 240.25], [0, 0, 1]])
    X = np.c_[rng.uniform(-1, 1, (20, 2)), rng.uniform(2, 6, 20)]
    uv = project(X, K)
    np.testing.assert_allclose(project(X, crop_K(K, 17, 31)), uv - [17, 31])
    np.testing.assert_allclose(project(X, pad_K(K, 5, 9)), uv + [5, 9])
    mirrored = X * [-1, 1, 1]
    uv_f = project(mirrored, flip_K(K, 640))
    np.testing.assert_allclose(uv_f[:, 0], 640 - uv[:, 0])
    np.testing.assert_allclose(uv_f[:, 1], uv[:, 1])
    # pixel content: a blob at uv lands at W - u after np.fliplr, in the corner convention
    img = _blob(200, 320, 100.3, 50.7)
    np.testing.assert_allclose(_centroid(img[:, ::-1]), [320 - 100.3, 50.7], atol=1e-6)
    np.testing.assert_allclose(scale_K(K, 2.0)[:2, :3], 2 * K[:2, :3])


def test_whole_body_box_is_unclipped_and_exact(standin_model):
    K = np.array([[1000.0, 0, 320], [0, 1000.0, 240], [0, 0, 1]])
    out = standin_model(betas=torch.zeros(2, 11), global_orient=torch.tensor([[np.pi, 0, 0]] * 2, dtype=torch.float32),
                        body_pose=torch.zeros(2, 69), transl=torch.tensor([[1.7, 0.3, 5.0], [0.0, 0.0, -3.0]]))
    v = out["vertices"].double().numpy()
    box = whole_body_box(v, K)
    uv = project(v[0], K)
    np.testing.assert_allclose(box[0], [uv[:, 0].min(), uv[:, 1].min(), uv[:, 0].max(), uv[:, 1].max()])
    assert box[0, 2] > 640 and box[0, 0] < 640  # crosses the right image border, not clipped
    assert np.isnan(box[1]).all()  # behind the camera: no box


def test_canonical_focal_is_exact_for_the_pelvis_and_measured_elsewhere():
    rng = np.random.default_rng(1)
    h, w = 720, 1280
    K = np.array([[1777.8, 0, 640.0], [0, 1777.8, 360.0], [0, 0, 1]])
    pelvis = np.c_[rng.uniform(-3, 3, (50, 2)), rng.uniform(3, 25, 50)]
    can = to_canonical_focal(pelvis, K, (h, w))
    K0 = np.array([[1000.0, 0, w / 2], [0, 1000.0, h / 2], [0, 0, 1]])
    np.testing.assert_allclose(project(can, K0), project(pelvis, K), atol=1e-9)
    np.testing.assert_allclose(can[:, 2], pelvis[:, 2] * 1000 / 1777.8)
    np.testing.assert_allclose(from_canonical_focal(can, K, (h, w)), pelvis, atol=1e-9)
    # scaling the image by s about its centre (K -> s K, size -> s size) gives canonical depth z / s exactly
    for s in (0.8, 1.25):
        Ks = scale_K(K, s)
        cs = to_canonical_focal(pelvis, Ks, (h * s, w * s))
        np.testing.assert_allclose(cs[:, 2], can[:, 2] / s, rtol=1e-12)
    # off-pelvis points are only approximately consistent: a point at depth offset b lands at
    # (u - c) (Z + b) / (Z + b f / f0) + c instead of u (docs/conventions.md)
    f = 1777.8
    offs = rng.uniform(-0.3, 0.3, (50, 3))
    u_real = project(pelvis + offs, K)
    u_can = project(can + offs, K0)  # the body moved rigidly to the canonical pelvis
    z, b = pelvis[:, 2:3], offs[:, 2:3]
    predicted = (u_real - K[:2, 2]) * (z + b) / (z + b * f / 1000) + [w / 2, h / 2]
    np.testing.assert_allclose(u_can, predicted, atol=1e-8)
    err = np.linalg.norm(u_can - u_real, axis=1)
    assert err.max() > 0.1
