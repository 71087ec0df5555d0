"""Shared fixtures of the model tests: the small model, Step-2 and Step-1 batches of the built-in sample."""

from __future__ import annotations

import pytest
import torch

from pmmd.augment import load_config


def deterministic_step1(size: int | None = None) -> dict:
    """Step-1 crops without random ops (only the centre-padded square crop, of side ``size`` if given)."""
    cfg = load_config("augment_step1")
    cfg["ops"] = [dict(o, **({"size": size} if size else {})) for o in cfg["ops"] if o["type"] == "SquareCrop"]
    return cfg


@pytest.fixture(scope="module")
def one_thread():
    """One torch thread: on a shared 2-core machine two threads per process were 3-8x slower (measured)."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture(scope="module", autouse=True)
def single_threaded(one_thread):
    """Autouse in every module that imports it: its tests run with one torch thread."""
    yield


@pytest.fixture(scope="module")
def model():
    """The small model (:func:`small_model`), built once per module."""
    return small_model()


@pytest.fixture(scope="session")
def step2_batch(agora_sample):
    from pmmd.data import Step2Dataset, collate

    d = Step2Dataset(agora_sample, seed=1)
    return collate([d[0], d[1]])


@pytest.fixture(scope="session")
def step1_batch(agora_sample):
    from pmmd.data import Step1CropDataset, collate

    d = Step1CropDataset(agora_sample, deterministic_step1())
    return collate([d[0], d[10]])


def small_model(**over) -> torch.nn.Module:
    from pmmd.model import build_model, load_model_config
    from pmmd.model.config import _merge

    torch.manual_seed(0)
    return build_model(_merge(load_model_config("model_small"), over))
