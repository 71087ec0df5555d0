"""ShardDataset under torch DataLoader workers (fork and spawn): every sample exactly once per epoch."""

from __future__ import annotations

import multiprocessing as mp
import os
from collections import Counter

import pytest

torch = pytest.importorskip("torch")
from torch.utils.data import DataLoader  # noqa: E402

from pmmd.shards import ShardDataset, run_conversion  # noqa: E402

from tests.helpers import shards as H


def keep(batch):
    return [(s["index"], s["source"], int(s["image"].sum()), s["depth"].shape, len(s["betas"])) for s in batch]


@pytest.fixture(scope="module")
def shards(tmp_path_factory):
    out = tmp_path_factory.mktemp("loader")
    run_conversion(H.make_units(9, 4), H.process_unit, out, H.SPEC, progress=False)
    return out


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore:This DataLoader will create")
@pytest.mark.parametrize("context", ["fork", "spawn"])
def test_four_workers_read_every_sample_once_per_epoch(shards, context):
    ds = ShardDataset(shards)
    want = [keep([ds[i]])[0] for i in range(len(ds))]  # the parent opened handles before forking, on purpose
    loader = DataLoader(ds, batch_size=3, shuffle=True, num_workers=4, collate_fn=keep,
                        multiprocessing_context=context, persistent_workers=True)
    for _ in range(2):
        got = [s for batch in loader for s in batch]
        assert Counter(s[0] for s in got) == Counter(range(len(ds)))
        assert sorted(got) == sorted(want)


_DS = None


def _child_handle_id(_):
    s = _DS[0]
    return os.getpid(), _DS._shards[0].file.id.id, s["source"]


def test_a_forked_child_opens_its_own_handle(shards):
    global _DS
    _DS = ShardDataset(shards)
    first = _DS[0]["source"]
    parent_id = _DS._shards[0].file.id.id
    with mp.get_context("fork").Pool(2) as pool:
        got = pool.map(_child_handle_id, range(4))
    assert all(pid != os.getpid() and hid != parent_id and src == first for pid, hid, src in got)
    assert _DS._shards[0].file.id.id == parent_id  # the parent's handle is untouched
