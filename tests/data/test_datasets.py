"""pmmd.data: target dict, collate, per-sample seeding independent of the worker count."""

from __future__ import annotations

import numpy as np
import torch

from pmmd.data import Step1CropDataset, Step2Dataset, collate, worker_init



def test_step2_targets_and_collate(shards):
    d = Step2Dataset(shards)
    img, t = d[0]
    assert img.dtype == torch.uint8 and img.shape == (3, 512, 832)
    p = len(t["boxes"])
    assert t["masks"].shape == (p, 512, 832) and t["depth"].shape == (512, 832)
    for k, shape in {"global_orient": (p, 3), "body_pose": (p, 69), "betas": (p, 11), "transl_canonical": (p, 3),
                     "pelvis_canonical": (p, 3), "joints2d": (p, 45, 3), "labels": (p,)}.items():
        assert tuple(t[k].shape) == shape, k
    assert torch.equal(t["masks"].sum((1, 2)).to(torch.int32), t["visible_pixels"])
    images, targets = collate([d[0], d[1]])
    assert images.shape == (2, 3, 512, 832) and len(targets) == 2


def test_same_samples_with_any_worker_count(shards):
    d = Step2Dataset(shards, seed=3)
    d.set_epoch(2)
    threads = torch.get_num_threads()
    torch.set_num_threads(2)  # workers run 1 thread: samples must not depend on it (pmmd.threads.torch_threads)
    try:
        ref = [d[i] for i in range(4)]
    finally:
        torch.set_num_threads(threads)
    dl = torch.utils.data.DataLoader(d, batch_size=2, num_workers=2, collate_fn=collate, worker_init_fn=worker_init)
    got = [x for images, targets in dl for x in zip(images, targets)]
    for (ia, ta), (ib, tb) in zip(ref, got):
        assert torch.equal(ia, ib)
        for k in ("boxes", "depth", "instance", "joints2d", "transl_canonical"):
            assert torch.equal(ta[k], tb[k]), k
    d.set_epoch(3)
    assert not all(torch.equal(d[i][0], ref[i][0]) for i in range(4))


def test_step1_items(shards):
    d = Step1CropDataset(shards)
    img, t = d[0]
    assert img.shape == (3, 256, 256) and len(t["boxes"]) == 1
    assert t["augment"]["source_person"] == int(d.items[0][1])
    assert np.isfinite(t["pelvis_canonical"].numpy()).all()


def _epoch(loader):
    return {int(t["index"]): (t["augment"].get("epoch"), img) for images, targets in loader
            for img, t in zip(images, targets)}


def test_samples_vary_per_epoch_without_set_epoch_in_persistent_workers(shards):
    d = Step2Dataset(shards, seed=5)
    dl = torch.utils.data.DataLoader(d, batch_size=1, sampler=[0, 1], num_workers=2, persistent_workers=True,
                                     collate_fn=collate, worker_init_fn=worker_init)
    first, second = _epoch(dl), _epoch(dl)
    assert not all(torch.equal(first[i][1], second[i][1]) for i in (0, 1))
    assert {i: e for i, (e, _) in first.items()} == {0: 0, 1: 0}
    assert {i: e for i, (e, _) in second.items()} == {0: 1, 1: 1}
    d.set_epoch(7)  # reaches the persistent workers
    a = _epoch(dl)
    d.set_epoch(7)
    b = _epoch(dl)
    assert {i: e for i, (e, _) in a.items()} == {0: 7, 1: 7}
    assert all(torch.equal(a[i][1], b[i][1]) for i in (0, 1))


def test_augment_preview_of_a_missing_or_empty_folder_is_one_line(tmp_path, capsys):
    from pmmd.cli.augment import main

    (tmp_path / "empty").mkdir()
    for path in (tmp_path / "missing", tmp_path / "empty"):
        assert main(["preview", str(path), "--out", str(tmp_path / "p.png")]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and err.startswith("pmmd-augment preview: ") and str(path) in err
    assert not (tmp_path / "p.png").exists()
