"""The z-buffer of :mod:`.zbuffer` in torch, batched over images and vectorised (CPU or CUDA), for rendering
depth / instance targets in the training step.

Same rules bit for bit (docs/rendering.md, "Z-buffer"): samples at pixel centres, top-left fill rule with
canonically ordered edge functions, depth as the screen-affine 1/z, near-plane clipping at ``NEAR``, back faces
culled by the sign of the projected area (winding from each body's volume), and at exactly equal 1/z the lower
body index keeps the pixel. In float64 (the default) it equals the numba kernel: identical instance maps and
depth to float32 rounding (tests/render/test_zbuffer.py). Work per image: one fragment per (triangle, pixel of its
bounding box), processed in chunks of at most ``chunk`` fragments.
"""

from __future__ import annotations

import torch

from .zbuffer import NEAR


def mask_boxes(masks: torch.Tensor, empty: float = float("nan")) -> torch.Tensor:
    """(N, H, W) bool masks -> (N, 4) float32 boxes [cmin, rmin, cmax + 1, rmax + 1] of their pixels (pixel-corner
    convention; the torch twin of :func:`pmmd.render.common.visible_boxes`); a mask without a pixel gets ``empty``
    in all four."""
    n, h, w = masks.shape
    cols, rows = masks.any(1), masks.any(2)
    ar_w = torch.arange(w, device=masks.device)
    ar_h = torch.arange(h, device=masks.device)
    big = max(h, w) + 1
    c0 = torch.where(cols, ar_w, big).amin(1)
    c1 = torch.where(cols, ar_w, -1).amax(1) + 1
    r0 = torch.where(rows, ar_h, big).amin(1)
    r1 = torch.where(rows, ar_h, -1).amax(1) + 1
    box = torch.stack([c0, r0, c1, r1], 1).float()
    return torch.where(cols.any(1)[:, None], box, torch.tensor(empty, device=masks.device))


def _edge(ax, ay, bx, by, px, py):
    """Edge function with the end points in canonical order (exactly antisymmetric; the numba kernel's
    ``_edge_setup``: the same operations in the same order)."""
    first = (ax < bx) | ((ax == bx) & (ay < by))
    x0, y0 = torch.where(first, ax, bx), torch.where(first, ay, by)
    dx, dy = torch.where(first, bx - ax, ax - bx), torch.where(first, by - ay, ay - by)
    return torch.where(first, 1.0, -1.0).to(ax.dtype) * (dx * (py - y0) - dy * (px - x0))


def _top_left(ax, ay, bx, by):
    dy = by - ay
    return (dy < 0) | ((dy == 0) & (bx - ax > 0))


def _project(X, Y, Z, cam):
    fx, sk, cx, fy, cy = (c[..., None] for c in cam.unbind(-1))
    return (fx * X + sk * Y) / Z + cx, (fy * Y) / Z + cy


def _clip(P, cam, near):
    """Triangles (T, 3, 3) camera points -> fan polygons: (T, 4) x, y, z of up to 4 points and their count.
    Only triangles crossing the near plane go through Sutherland-Hodgman; the others keep their vertices."""
    T = P.shape[0]
    z = P[..., 2]
    inside = z > near
    n_in = inside.sum(1)
    gx, gy = _project(P[..., 0], P[..., 1], torch.where(inside, z, torch.ones_like(z)), cam)
    pad = torch.zeros(T, 1, dtype=P.dtype, device=P.device)
    qx, qy, qz = torch.cat([gx, pad], 1), torch.cat([gy, pad], 1), torch.cat([z, pad], 1)
    m = torch.where(n_in == 3, 3, 0)
    part = torch.nonzero((n_in > 0) & (n_in < 3), as_tuple=True)[0]
    if len(part):
        Pp, zp, ins, c = P[part], z[part], inside[part], cam[part]
        nxt = torch.tensor([1, 2, 0], device=P.device)
        Q = Pp[:, nxt]
        zq = Q[..., 2]
        cross = ins != (zq > near)
        s = (near - zp) / torch.where(cross, zq - zp, torch.ones_like(zp))
        X = Pp[..., 0] + s * (Q[..., 0] - Pp[..., 0])
        Y = Pp[..., 1] + s * (Q[..., 1] - Pp[..., 1])
        nearz = torch.full_like(zp, near)
        cx_, cy_ = _project(X, Y, nearz, c)
        # slots (vertex j, crossing j -> j+1) for j = 0, 1, 2, in Sutherland-Hodgman order
        sx = torch.stack([gx[part], cx_], -1).flatten(1)
        sy = torch.stack([gy[part], cy_], -1).flatten(1)
        sz = torch.stack([zp, nearz], -1).flatten(1)
        ok = torch.stack([ins, cross], -1).flatten(1)
        order = torch.argsort((~ok).to(torch.int8), dim=1, stable=True)[:, :4]
        qx[part], qy[part], qz[part] = (torch.gather(a, 1, order) for a in (sx, sy, sz))
        m[part] = ok.sum(1)
    return qx, qy, qz, m


def render_batch(vertices: torch.Tensor, faces: torch.Tensor, K: torch.Tensor, image_size: tuple[int, int], *,
                 valid: torch.Tensor | None = None, cull_backfaces: bool = True, near: float = NEAR,
                 dtype: torch.dtype = torch.float64, chunk: int = 1 << 22) -> dict[str, torch.Tensor]:
    """Depth (B, H, W) float32 (0 = background), instance (B, H, W) uint8 (k + 1 = body k, 0 = background),
    visible_pixels and alone_pixels (B, P) int64 of bodies ``vertices`` (B, P, V, 3) in the camera frame, with
    shared ``faces`` (F, 3) and intrinsics ``K`` (B, 3, 3) or (3, 3); ``valid`` (B, P) masks padding bodies."""
    dev = vertices.device
    B, P = vertices.shape[:2]
    if P > 255:
        raise ValueError(f"instance map is uint8: at most 255 bodies, got {P}")
    h, w = int(image_size[0]), int(image_size[1])
    V = vertices.to(dtype)
    K = torch.as_tensor(K, dtype=dtype, device=dev)
    K = (K / K[..., 2:3, 2:3]).expand(B, 3, 3)
    cam = torch.stack([K[:, 0, 0], K[:, 0, 1], K[:, 0, 2], K[:, 1, 1], K[:, 1, 2]], -1)  # (B, 5)
    faces = torch.as_tensor(faces, dtype=torch.long, device=dev)
    valid = torch.ones(B, P, dtype=torch.bool, device=dev) if valid is None else valid.to(dev, torch.bool)
    tri = V[:, :, faces]  # (B, P, F, 3, 3)
    F = faces.shape[0]
    front = torch.zeros(B, P, dtype=dtype, device=dev)
    if cull_backfaces:
        a, b, c = tri.unbind(-2)
        vol = (a * torch.linalg.cross(b, c)).sum(-1).sum(-1)
        front = torch.where(vol >= 0, -1.0, 1.0).to(dtype)
    ib, pb = torch.nonzero(valid, as_tuple=True)
    tri = tri[ib, pb].reshape(-1, 3, 3)  # (T, 3, 3) triangles of valid bodies, body-major as the numba kernel
    img = ib.repeat_interleave(F)
    body = pb.repeat_interleave(F)
    qx, qy, qz, m = _clip(tri, cam[img], near)
    frags = []
    for fan in range(2):  # (q0, q1, q2) and, for quads, (q0, q2, q3)
        sel = torch.nonzero(m >= fan + 3, as_tuple=True)[0]
        ax, ay, az = qx[sel, 0], qy[sel, 0], qz[sel, 0]
        bx, by, bz = qx[sel, fan + 1], qy[sel, fan + 1], qz[sel, fan + 1]
        cx, cy, cz = qx[sel, fan + 2], qy[sel, fan + 2], qz[sel, fan + 2]
        area = _edge(ax, ay, bx, by, cx, cy)
        keep = (area != 0) & torch.isfinite(area)  # as the kernel: zero, NaN or inf area draws nothing
        if cull_backfaces:
            keep &= ~(area * front[img[sel], body[sel]] < 0)
        k = torch.nonzero(keep, as_tuple=True)[0]
        sel, area = sel[k], area[k]
        ax, ay, az, bx, by, bz, cx, cy, cz = (t[k] for t in (ax, ay, az, bx, by, bz, cx, cy, cz))
        neg = area < 0
        bx, cx = torch.where(neg, cx, bx), torch.where(neg, bx, cx)
        by, cy = torch.where(neg, cy, by), torch.where(neg, by, cy)
        bz, cz = torch.where(neg, cz, bz), torch.where(neg, bz, cz)
        c0 = torch.ceil(torch.minimum(torch.minimum(ax, bx), cx) - 0.5).clamp(0, w)
        c1 = torch.floor(torch.maximum(torch.maximum(ax, bx), cx) - 0.5).clamp(-1, w - 1)
        r0 = torch.ceil(torch.minimum(torch.minimum(ay, by), cy) - 0.5).clamp(0, h)
        r1 = torch.floor(torch.maximum(torch.maximum(ay, by), cy) - 0.5).clamp(-1, h - 1)
        nc, nr = (c1 - c0 + 1).clamp(min=0).long(), (r1 - r0 + 1).clamp(min=0).long()
        n = nc * nr
        k = torch.nonzero(n, as_tuple=True)[0]
        geo = [t[k] for t in (ax, ay, az, bx, by, bz, cx, cy, cz)]
        c0, r0, nc, n, ti = c0[k].long(), r0[k].long(), nc[k], n[k], sel[k]
        csum = torch.cumsum(n, 0)
        start = 0
        while start < len(n):  # chunks of triangles holding at most `chunk` fragments (at least one triangle)
            hi = max(start + 1, int(torch.searchsorted(csum, csum[start] - n[start] + chunk, right=True)))
            frags.append(_fragments([g[start:hi] for g in geo], c0[start:hi], r0[start:hi], nc[start:hi],
                                    n[start:hi], img[ti[start:hi]], body[ti[start:hi]]))
            start = hi
    return _resolve(frags, B, P, h, w, dtype, dev)


def _fragments(geo, c0, r0, nc, n, img, body):
    ax, ay, az, bx, by, bz, cx, cy, cz = geo
    t = torch.repeat_interleave(torch.arange(len(n), device=n.device), n)
    local = torch.arange(int(n.sum()), device=n.device) - torch.repeat_interleave(torch.cumsum(n, 0) - n, n)
    r = r0[t] + local // nc[t]
    c = c0[t] + local % nc[t]
    px, py = c.to(ax.dtype) + 0.5, r.to(ax.dtype) + 0.5
    ax, ay, bx, by, cx, cy = (g[t] for g in (ax, ay, bx, by, cx, cy))
    e0 = _edge(bx, by, cx, cy, px, py)
    e1 = _edge(cx, cy, ax, ay, px, py)
    e2 = _edge(ax, ay, bx, by, px, py)
    ins = ((e0 > 0) | ((e0 == 0) & _top_left(bx, by, cx, cy))) & \
          ((e1 > 0) | ((e1 == 0) & _top_left(cx, cy, ax, ay))) & \
          ((e2 > 0) | ((e2 == 0) & _top_left(ax, ay, bx, by)))
    e0, e1, e2, t = e0[ins], e1[ins], e2[ins], t[ins]
    iz = (e0 * (1.0 / az[t]) + e1 * (1.0 / bz[t]) + e2 * (1.0 / cz[t])) / (e0 + e1 + e2)
    return img[t], body[t], r[ins], c[ins], iz


def _resolve(frags, B, P, h, w, dtype, dev):
    hw = h * w
    if frags:
        img, body, r, c, iz = (torch.cat(x) for x in zip(*frags))
    else:
        img = body = r = c = torch.zeros(0, dtype=torch.long, device=dev)
        iz = torch.zeros(0, dtype=dtype, device=dev)
    pix = img * hw + r * w + c
    zbuf = torch.zeros(B * hw, dtype=dtype, device=dev).scatter_reduce(0, pix, iz, "amax")
    win = iz == zbuf[pix]  # nearest fragments; the lowest body among them keeps the pixel
    lab = torch.full((B * hw,), P, dtype=torch.long, device=dev).scatter_reduce(0, pix[win], body[win], "amin")
    hit = zbuf > 0
    inst = torch.where(hit, lab + 1, 0).to(torch.uint8).view(B, h, w)
    depth = torch.where(hit, 1.0 / torch.where(hit, zbuf, 1.0), 0.0).to(torch.float32).view(B, h, w)
    visible = torch.bincount((torch.arange(B, device=dev)[:, None] * (P + 1) + inst.view(B, -1).long()).view(-1),
                             minlength=B * (P + 1)).view(B, P + 1)[:, 1:]
    key = torch.unique((img * P + body) * hw + r * w + c)
    alone = torch.bincount(key // hw, minlength=B * P).view(B, P)
    return dict(depth=depth, instance=inst, visible_pixels=visible, alone_pixels=alone)
