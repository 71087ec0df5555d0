"""Fixtures of the model tests: the small model and Step-2 / Step-1 batches of the built-in AGORA sample."""

from __future__ import annotations

import pytest

from tests.helpers.model import deterministic_step1, small_model


@pytest.fixture(scope="module")
def model():
    """The small model (:func:`tests.helpers.model.small_model`), built once per module."""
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
