"""PyTorch datasets over pmmd shards for the paper's two training steps (docs/augmentation.md)."""

from .datasets import Step1CropDataset, Step2Dataset, collate, to_target, worker_init

__all__ = ["Step1CropDataset", "Step2Dataset", "collate", "to_target", "worker_init"]
