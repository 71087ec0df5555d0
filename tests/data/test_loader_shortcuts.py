"""What lets the loaders skip work without changing a sample (shard schema 6): the converter's flipped boxes (the
flip poses nothing) and the lazily read maps (read only where a sample uses the stored ones)."""

from pathlib import Path

import numpy as np
import pytest
import torch

from pmmd.augment import Pipeline, apply_flip, begin, body_models_for, load_config, sample_rng
from pmmd.data import Step1CropDataset, Step2Dataset, to_target
from pmmd.record import INSTANCE_UNLABELLED
from pmmd.shards import ShardDataset
from pmmd.shards import reader as R


pytestmark = pytest.mark.usefixtures("one_thread")
SCHEMA3 = Path(__file__).resolve().parents[1] / "fixtures" / "schema3-shard-00000.h5"


@pytest.fixture(scope="module")
def bodies(agora_sample):
    return body_models_for(ShardDataset(agora_sample))


def _flip(record, bodies):
    rec, st = begin(record, bodies)
    apply_flip(rec, st)
    return rec, st


def test_stored_flipped_boxes_are_the_boxes_of_the_posed_mirrored_bodies(agora_sample, bodies):
    ds = ShardDataset(agora_sample)
    for i in range(len(ds)):
        r = ds[i]
        assert np.isfinite(r["bbox_body_flipped"]).all()
        stored, st = _flip(r, bodies)
        assert st.verts is None and st.ops[-1]["exact_boxes"]  # nothing posed
        posed, st = _flip(dict(r, bbox_body_flipped=np.full_like(r["bbox_body_flipped"], np.nan)), bodies)
        assert st.verts is not None
        # the same mirrored parameters, forward (batch-independent) and box function: the same boxes
        assert np.array_equal(stored["bbox_body"], posed["bbox_body"])
        assert not np.allclose(stored["bbox_body"], r["bbox_body"])  # flipped, not the stored view's boxes


def test_a_flip_after_another_op_poses(agora_sample, bodies):
    from pmmd.augment import image_affine

    rec, st = begin(ShardDataset(agora_sample)[0], bodies)
    image_affine(rec, st, np.diag([0.5, 0.5, 1.0]), (360, 640))  # the stored flipped boxes are of the stored view
    st.ops.append({"op": "test"})
    apply_flip(rec, st)
    assert st.verts is not None


@pytest.mark.parametrize("maps", ["render", "warp", "deferred"])
def test_lazily_read_maps_give_the_targets_of_eagerly_read_ones(agora_sample, bodies, maps):
    cfg = dict(load_config("augment_step2"), maps=maps)
    lazy = Step2Dataset(agora_sample, cfg, seed=3)
    eager = ShardDataset(agora_sample)
    pipe = Pipeline(cfg, bodies)
    for i in range(len(lazy)) if maps == "render" else (0, 3, 6):
        ia, ta = lazy[i]
        ib, tb = to_target(pipe(eager[i], sample_rng(3, 0, i)))
        assert torch.equal(ia, ib)
        assert set(ta) == set(tb)
        for k, v in ta.items():
            if torch.is_tensor(v):
                assert torch.equal(v, tb[k]) if not v.is_floating_point() else torch.allclose(
                    v, tb[k], rtol=0, atol=0, equal_nan=True), k


def test_maps_are_read_only_where_a_sample_uses_them(agora_sample, monkeypatch):
    reads = []
    real = R._Shard.maps
    monkeypatch.setattr(R._Shard, "maps", lambda self, j, metres=True: reads.append(j) or real(self, j, metres))
    Step2Dataset(agora_sample, seed=0)[0]  # re-rendered, no unlabelled bodies in the image: not read
    assert reads == []
    Step2Dataset(agora_sample, dict(load_config("augment_step2"), maps="warp"), seed=0)[0]
    assert reads == [0]
    Step1CropDataset(agora_sample, seed=0)[0]
    assert reads == [0]


def test_an_image_with_unlabelled_bodies_reads_its_maps(agora_sample, monkeypatch):
    reads = []
    real = R._Shard.maps

    def maps(self, j, metres=True):
        reads.append(j)
        d, inst = real(self, j, metres)
        return d, np.where(inst == 1, INSTANCE_UNLABELLED, inst).astype(np.uint8)

    monkeypatch.setattr(R._Shard, "maps", maps)
    ds = Step2Dataset(agora_sample, seed=0)
    s = ds.shards._shard(0)
    monkeypatch.setattr(s, "unlabelled", np.where(np.arange(len(s.unlabelled)) == 0, 7, s.unlabelled))
    t = ds[0][1]
    assert reads == [0] and (t["instance"] == INSTANCE_UNLABELLED).any()


def test_older_shards_say_nothing_and_are_read_as_before():
    r = ShardDataset(SCHEMA3)[0]
    assert r["unlabelled_pixels"] == -1  # unknown: the loaders read the maps
    assert r["bbox_body_flipped"].shape == (len(r["global_orient"]), 4) and np.isnan(r["bbox_body_flipped"]).all()


def _copy_shard(agora_sample, tmp_path):
    import shutil

    src = sorted(Path(agora_sample).glob("shard-*.h5"))[0]
    dst = tmp_path / src.name
    shutil.copy(src, dst)
    return dst


def test_a_wrong_unlabelled_count_is_found_by_verify_and_a_wrong_length_refused(agora_sample, tmp_path):
    import h5py

    from pmmd.shards import ShardError
    from pmmd.shards import schema as S
    from pmmd.shards.inspect import verify

    from tests.helpers.shards import reseal

    path = _copy_shard(agora_sample, tmp_path)
    with h5py.File(path, "r+") as f:
        f[S.D_UNLABELLED][1] = 5  # the loaders would skip the maps of an image that holds id-255 pixels, or not
    reseal(path)  # as if written so: what is checked is the count, not the bytes
    problems, _ = verify(path, progress=False)
    assert any("unlabelled_pixels says 5" in p for p in problems), problems
    with h5py.File(path, "r+") as f:
        del f[S.D_UNLABELLED]
        f.create_dataset(S.D_UNLABELLED, data=np.zeros(1, np.int64))
    reseal(path)
    with pytest.raises(ShardError, match="unlabelled_pixels"):
        ShardDataset(path)[0]


def test_an_in_memory_record_without_flipped_boxes_is_augmented(agora_sample, bodies):
    r = dict(ShardDataset(agora_sample)[0])
    del r["bbox_body_flipped"]
    cfg = load_config("augment_step1")
    for op in cfg["ops"]:
        if op["type"] == "HorizontalFlip":
            op["p"] = 1.0
    out = Pipeline(cfg, bodies)(r, sample_rng(0, 0, 0), focus=0)
    assert len(out["global_orient"]) == 1 and out["augment"]["ops"][0]["exact_boxes"]
