"""pmmd.evaluate metrics and the f = 1000 normalisation: each test can fail on a wrong formula."""

import numpy as np
import pytest
import torch

from pmmd.evaluate import gpe, gpve, mpjpe, pa_mpjpe, pa_pve, procrustes_align, pve, root_align
from pmmd.evaluate.engine import canonical
from pmmd.geometry import CANONICAL_FOCAL, canvas_K, fit_to_canvas, project


def _rotation(rng):
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return q * np.sign(np.linalg.det(q))


@pytest.fixture()
def joints():
    return np.random.default_rng(0).normal(scale=0.3, size=(5, 24, 3))


def test_similarity_transformed_gt_has_zero_pa_mpjpe_but_positive_mpjpe(joints):
    rng = np.random.default_rng(1)
    pred = np.stack([1.3 * j @ _rotation(rng).T + rng.normal(size=3) for j in joints])
    assert np.all(pa_mpjpe(pred, joints) < 1e-6)
    assert np.all(pa_pve(pred, joints) < 1e-6)
    assert np.all(mpjpe(pred, joints) > 10.0)
    assert np.all(pve(pred, joints) > 10.0)


def test_procrustes_never_reflects(joints):
    mirrored = joints * np.array([-1.0, 1.0, 1.0])  # a reflection is not a similarity transform
    assert np.all(pa_mpjpe(mirrored, joints) > 1.0)
    aligned = procrustes_align(mirrored, joints)
    # the best proper rotation is worse than the (forbidden) reflection back
    assert np.all(np.linalg.norm(aligned - joints, axis=-1).mean(-1) > 1e-3)


def test_pa_mpjpe_matches_a_per_sample_reference(joints):
    rng = np.random.default_rng(2)
    pred = joints + rng.normal(scale=0.05, size=joints.shape)
    ref = []
    for p, g in zip(pred, joints):  # Umeyama's closed form, written independently
        mp, mg = p.mean(0), g.mean(0)
        cov = (g - mg).T @ (p - mp) / len(p)
        u, d, vt = np.linalg.svd(cov)
        s = np.diag([1, 1, np.sign(np.linalg.det(u @ vt))])
        r = u @ s @ vt
        c = np.trace(np.diag(d) @ s) / ((p - mp) ** 2).sum(1).mean()
        ref.append(np.linalg.norm(c * (p - mp) @ r.T + mg - g, axis=1).mean() * 1000)
    np.testing.assert_allclose(pa_mpjpe(pred, joints), ref, rtol=1e-9)


def test_translation_offset_gives_gpe_gpve_equal_to_offset(joints):
    d = np.array([0.3, -1.2, 4.0])
    verts = joints + np.array([0.0, 0.0, 8.0])
    pel = verts[:, 0]
    np.testing.assert_allclose(gpe(pel + d, pel), np.linalg.norm(d) * 1000)
    np.testing.assert_allclose(gpve(verts + d, verts), np.linalg.norm(d) * 1000)
    # root-aligned local errors do not see the offset
    np.testing.assert_allclose(mpjpe(root_align(verts + d, pel + d), root_align(verts, pel)), 0, atol=1e-9)


def test_metrics_accept_torch_and_reject_bad_shapes(joints):
    np.testing.assert_allclose(mpjpe(torch.as_tensor(joints), torch.as_tensor(joints + 0.001)), 1.0 * np.sqrt(3),
                               rtol=1e-6)
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        gpe(joints, joints)
    with pytest.raises(ValueError, match="pred and gt"):
        mpjpe(joints, joints[:, :10])


@pytest.mark.parametrize("size", [(720, 1280), (1920, 1080)])
def test_f1000_keeps_the_pelvis_pixel_and_scales_depth(size):
    K = np.array([[1700.0, 0.0, size[1] / 2 + 13.0], [0.0, 1710.0, size[0] / 2 - 7.0], [0.0, 0.0, 1.0]])
    pel = np.array([[1.1, -0.4, 9.0], [-3.0, 1.5, 21.0], [0.2, 0.1, 2.3]])
    canvas = (512, 832)
    s, _, _ = fit_to_canvas(size, canvas)
    pc = canonical(pel, K, size, canvas)
    f_eff = s * (K[0, 0] + K[1, 1]) / 2
    np.testing.assert_allclose(pc[:, 2], pel[:, 2] * CANONICAL_FOCAL / f_eff, rtol=1e-12)
    Kc = np.array([[CANONICAL_FOCAL, 0, canvas[1] / 2], [0, CANONICAL_FOCAL, canvas[0] / 2], [0, 0, 1.0]])
    np.testing.assert_allclose(project(pc, Kc), project(pel, canvas_K(K, size, canvas)), atol=1e-9)
    # the stored-image variant: depth x 1000 / f, same pixel in the stored image
    pi = canonical(pel, K, size, None)
    np.testing.assert_allclose(pi[:, 2], pel[:, 2] * CANONICAL_FOCAL / ((K[0, 0] + K[1, 1]) / 2), rtol=1e-12)
    Ki = np.array([[CANONICAL_FOCAL, 0, size[1] / 2], [0, CANONICAL_FOCAL, size[0] / 2], [0, 0, 1.0]])
    np.testing.assert_allclose(project(pi, Ki), project(pel, K), atol=1e-9)
