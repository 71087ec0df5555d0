"""Exact augmentation of pmmd records: image-space ops that update K, SMPL and every target together.

See docs/augmentation.md. Entry points: :class:`Pipeline` (from pipelines/augment_step*.yaml), the op
classes, and :func:`sample_rng` for per-sample seeding.
"""

from .bodies import BodyModels, body_models_for
from .core import begin, finish, image_affine, select_persons
from .geometric import (HorizontalFlip, InPlaneRotation, Padding3D, RotatePortrait, SquareCrop, apply_flip,
                        apply_rotate90, apply_rotation)
from .photometric import ColorJitter, SyntheticOcclusion
from .pipeline import OPS, Pipeline, load_config, sample_rng
from .state import AugState
from .tables import KEYPOINT_PERMS, keypoint_permutation, mirror_smpl_pose
from .targets import add_canonical, canonical_K

__all__ = [
    "AugState", "BodyModels", "ColorJitter", "HorizontalFlip", "InPlaneRotation", "KEYPOINT_PERMS", "OPS",
    "Padding3D", "Pipeline", "RotatePortrait", "SquareCrop", "SyntheticOcclusion", "add_canonical", "apply_flip",
    "apply_rotate90", "apply_rotation", "begin", "body_models_for", "canonical_K", "finish", "image_affine",
    "keypoint_permutation", "load_config", "mirror_smpl_pose", "sample_rng", "select_persons",
]
