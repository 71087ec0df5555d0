"""``Step2Dataset`` (augmented full images on the 512 x 832 canvas) and ``Step1CropDataset`` (one 256 x 256
crop per person), returning ``(image, target)``; ``collate`` batches them with targets as torchvision detection
models take them (a list of target dicts; its models take the uint8 images as ``list(images.float() / 255)``),
``collate_padded`` as dense tensors (docs/augmentation.md lists the target dict)."""

from __future__ import annotations

import os
from typing import Any, Sequence

import numpy as np
import torch

from pmmd.augment import Pipeline, body_models_for, load_config, sample_rng
from pmmd.augment.deferred import KEYS as DEFERRED_KEYS
from pmmd.data.epochs import EpochCounter
from pmmd.shards import ShardDataset
from pmmd.shards import schema as S
from pmmd.shards.reader import open_shard, read_dataset

from .joints import COMMON_JOINTS_FORMAT, common_slots, to_common

PERSON_LABEL = 1  # torchvision's detection convention: 0 = background, 1.. = classes; pmmd has one class, person

PERSON_KEYS = ("global_orient", "body_pose", "betas", "transl", "pelvis", "transl_canonical", "pelvis_canonical",
               "joints2d", "joints3d", "truncation", "occlusion", "visible_pixels", "is_kid", "is_valid",
               "has_smpl", "has_transl", "has_joints2d", "has_joints3d", "person_id")


def to_target(rec: dict[str, Any]) -> tuple[torch.Tensor, dict[str, Any]]:
    """(image uint8 (3, H, W) RGB, target dict) of an augmented record."""
    image = torch.from_numpy(np.ascontiguousarray(rec["image"].transpose(2, 0, 1)))
    p = len(rec["global_orient"])
    t: dict[str, Any] = {
        "boxes": torch.from_numpy(rec["bbox_body"].astype(np.float32)),
        "boxes_visible": torch.from_numpy(rec["bbox_visible"].astype(np.float32)),
        "labels": torch.full((p,), PERSON_LABEL, dtype=torch.int64),
        # regions that are neither positive nor background (crowds, persons without a usable label), canvas xyxy
        "ignore_boxes": torch.from_numpy(np.asarray(rec.get("ignore_boxes", np.zeros((0, 4))), np.float32)),
        "gender": torch.from_numpy(rec["gender"].astype(np.int64)),
        "K": torch.from_numpy(np.asarray(rec["K"], np.float64)),
        "K_canonical": torch.from_numpy(rec["K_canonical"]),
        "image_size": torch.from_numpy(np.asarray(rec["image_size"], np.int64)),
        "index": int(rec.get("index", -1)),
        "dataset": str(rec.get("dataset", "")),
        "joints2d_format": str(rec.get("joints2d_format", "")),
        "joints3d_format": str(rec.get("joints3d_format", "")),
        "joints_common_format": COMMON_JOINTS_FORMAT,
        "augment": rec.get("augment", {}),
    }
    for k in PERSON_KEYS:
        t[k] = torch.from_numpy(np.ascontiguousarray(rec[k]))
    # one layout for mixed-dataset batches (pmmd.data.joints, docs/joints.md)
    j2, v2 = to_common(rec["joints2d"], t["joints2d_format"], confidence=True, present=rec["has_joints2d"])
    j3, v3 = to_common(rec["joints3d"], t["joints3d_format"], present=rec["has_joints3d"])
    t["joints2d_common"], t["joints2d_common_valid"] = torch.from_numpy(j2), torch.from_numpy(v2)
    t["joints3d_common"], t["joints3d_common_valid"] = torch.from_numpy(j3), torch.from_numpy(v3)
    if "instance" in rec:
        inst = rec["instance"]
        t["depth"] = torch.from_numpy(rec["depth"])
        t["instance"] = torch.from_numpy(inst)
        t["masks"] = torch.from_numpy(inst[None] == np.arange(1, p + 1, dtype=np.uint8)[:, None, None])
    for k in DEFERRED_KEYS:  # maps: deferred (pmmd.augment.deferred.DeferredMaps draws depth, instance and masks)
        if k in rec:
            t[k] = torch.from_numpy(np.ascontiguousarray(rec[k]))
    t["valid"] = torch.from_numpy(rec["valid"])
    t["valid_box"] = torch.from_numpy(valid_box(rec["valid"]))
    return image, t


def valid_box(valid: np.ndarray) -> np.ndarray:
    """Pixel-corner box (x1, y1, x2, y2) float32 of the canvas pixels holding image content (zeros if none):
    the area Center-Padding RoI-Align may read (pmmd.model)."""
    rows, cols = np.flatnonzero(valid.any(1)), np.flatnonzero(valid.any(0))
    if not len(rows):
        return np.zeros(4, np.float32)
    return np.array([cols[0], rows[0], cols[-1] + 1, rows[-1] + 1], np.float32)


def collate(batch: Sequence[tuple[torch.Tensor, dict[str, Any]]]) -> tuple[torch.Tensor, list[dict[str, Any]]]:
    """Images stacked to (B, 3, H, W) uint8; targets kept as a list (person counts differ)."""
    return torch.stack([b[0] for b in batch]), [b[1] for b in batch]


def to_device(targets, device: str | torch.device, non_blocking: bool = False):
    """Targets (a dict, or a list of them, as :func:`collate` or :func:`collate_padded` make) with every tensor
    moved to ``device``; strings, numbers and the ``augment`` record are kept as they are."""
    if isinstance(targets, (list, tuple)):
        return type(targets)(to_device(t, device, non_blocking) for t in targets)
    return {k: v.to(device, non_blocking=non_blocking) if torch.is_tensor(v) else v for k, v in targets.items()}


PADDED_PERSON_KEYS = ("boxes", "boxes_visible", "labels", "gender") + PERSON_KEYS + (
    "joints2d_common", "joints2d_common_valid", "joints3d_common", "joints3d_common_valid")
#: person fields in each image's own keypoint format (``joints2d_format``, ``joints3d_format``: J, J3 differ between
#: datasets), padded to the batch's largest by :func:`collate_padded`
NATIVE_JOINT_KEYS = ("joints2d", "joints3d")


def _slots(joints: torch.Tensor) -> int:
    """J of a (P, J, ...) joint array (0 for an empty one without a joint axis)."""
    return int(joints.shape[1]) if joints.dim() > 1 else 0


def collate_padded(batch: Sequence[tuple[torch.Tensor, dict[str, Any]]], max_persons: int | None = None
                   ) -> tuple[torch.Tensor, dict[str, Any]]:
    """Images (B, 3, H, W) and one target dict of dense tensors, ROMP-style: every person field padded to
    (B, M, ...) with ``person_valid`` (B, M) marking real persons (padding is 0 / False; ``labels`` 0 =
    background). ``M`` = ``max_persons`` or the batch's largest person count. ``num_persons`` (B,) is each image's
    true count: persons beyond ``M`` are left out of the dense tensors but counted there (never silently), with
    ``masks`` (B, M, H, W) and ``person_index`` (B, M) giving each slot's index in the image's own target. Image
    fields (K, depth, instance, valid, ...) are stacked; ``dataset`` etc. become lists; ``ignore_boxes`` is padded
    to (B, G, 4) with ``ignore_valid`` (B, G) (G = the batch's largest count).

    Any mix of datasets batches: ``joints2d`` (B, M, J, 3) and ``joints3d`` (B, M, J3, 3) keep each image's own
    format (``joints2d_format``, ``joints3d_format``, one per image) and are zero-padded to the batch's largest
    J / J3, with ``joints2d_native_valid`` (B, J) / ``joints3d_native_valid`` (B, J3) True for the slots of the
    image's format; ``joints2d_common`` / ``joints3d_common`` hold the same keypoints in one layout for every
    dataset (docs/joints.md)."""
    images = torch.stack([b[0] for b in batch])
    targets = [b[1] for b in batch]
    if any("deferred_order" in t for t in targets):
        raise ValueError("maps: deferred samples are drawn per image by pmmd.augment.deferred.DeferredMaps: batch "
                         "them with pmmd.data.collate (or use maps: render with collate_padded)")
    counts = torch.tensor([len(t["boxes"]) for t in targets], dtype=torch.int64)
    m = int(counts.max()) if max_persons is None and len(targets) else int(max_persons or 0)
    out: dict[str, Any] = {"num_persons": counts, "person_valid": torch.zeros(len(targets), m, dtype=torch.bool),
                           "person_index": torch.full((len(targets), m), -1, dtype=torch.int64)}
    keys = PADDED_PERSON_KEYS + (("masks",) if "masks" in targets[0] else ())
    for k in keys:
        ref = targets[0][k]
        trailing = tuple(int(max(n)) for n in zip(*(t[k].shape[1:] for t in targets)))  # the batch's largest
        out[k] = ref.new_zeros((len(targets), m) + trailing)
    for k in NATIVE_JOINT_KEYS:  # (B, J): the slots of each image's format
        out[f"{k}_native_valid"] = torch.zeros(len(targets), _slots(out[k][0]), dtype=torch.bool)
    for b, t in enumerate(targets):
        n = min(int(counts[b]), m)
        out["person_valid"][b, :n] = True
        out["person_index"][b, :n] = torch.arange(n)
        for k in keys:
            v = t[k][:n]
            out[k][(b, slice(0, n)) + tuple(slice(0, d) for d in v.shape[1:])] = v
        for k in NATIVE_JOINT_KEYS:
            out[f"{k}_native_valid"][b, :_slots(t[k])] = True
    g = max((len(t["ignore_boxes"]) for t in targets), default=0)
    out["ignore_boxes"] = torch.zeros(len(targets), g, 4)
    out["ignore_valid"] = torch.zeros(len(targets), g, dtype=torch.bool)
    for b, t in enumerate(targets):
        out["ignore_boxes"][b, :len(t["ignore_boxes"])] = t["ignore_boxes"]
        out["ignore_valid"][b, :len(t["ignore_boxes"])] = True
    for k, v in targets[0].items():
        if k in keys or k == "ignore_boxes":
            continue
        if torch.is_tensor(v):
            out[k] = torch.stack([t[k] for t in targets])
        else:
            out[k] = [t[k] for t in targets]
    return images, out


def worker_init(_worker_id: int) -> None:
    """DataLoader ``worker_init_fn``: one torch thread per worker (workers are the parallelism).

    Not ``cv2.setNumThreads``: called in a forked child of a process that used OpenCV's thread pool, it hangs
    (observed with opencv-python-headless); set it in the parent before the DataLoader starts instead.
    """
    torch.set_num_threads(1)


class _Base(torch.utils.data.Dataset):
    step = 2

    def __init__(self, shards, config=None, *, seed: int | None = None, smpl_dir: str | os.PathLike | None = None,
                 allow_other_model: bool = False) -> None:
        self.config = load_config(config, self.step)
        self.shards = ShardDataset(shards, maps="lazy")  # maps read only where a sample uses them
        for k in range(len(self.shards.paths)):  # refuse here, not in a worker, what to_target cannot map
            a = self.shards.shard_attrs(k)
            common_slots(a["joints2d_format"], int(a["spec"]["num_joints2d"]))
            common_slots(a["joints3d_format"], int(a["spec"]["num_joints3d"]))
        # real SMPL shards: the model files must be there and be the ones the shards were made with
        self.bodies = body_models_for(self.shards, smpl_dir, allow_other_model)
        self.pipeline = Pipeline(self.config, self.bodies)
        self.seed = int(self.config.get("seed", 0) if seed is None else seed)
        self._index()
        self.epochs = EpochCounter(len(self))

    def _index(self) -> None:
        """Build what ``__len__`` needs (before the epoch counter is made)."""

    @property
    def epoch(self) -> int | None:
        """The epoch given to :meth:`set_epoch` (None: each sample counts its own reads, see docs/augmentation.md)."""
        return self.epochs.fixed

    def set_epoch(self, epoch: int) -> None:
        """Samples are a function of (seed, epoch, index) from now on, in this process and in every DataLoader
        worker (persistent ones too). Without it, sample i's k-th read is augmented for epoch k."""
        self.epochs.set(epoch)


class Step2Dataset(_Base):
    """One augmented full image per stored image (pipelines/augment_step2.yaml by default: flip, 3D padding onto the
    512 x 832 canvas, colour jitter, maps re-rendered), built from :class:`pmmd.shards.ShardDataset` shards.

    ``dataset[i]`` returns ``(image, target)`` for the canvas of H x W pixels, P labelled persons, G ignore regions,
    J / J3 the shard's joint counts (docs/augmentation.md, "Datasets"); every position is in canvas pixels
    (pixel-corner convention) and every 3D quantity in metres in the camera frame of the augmented image:

    - ``image`` (``UInt8Tensor[3, H, W]``): RGB, not normalised;
    - ``boxes`` (``FloatTensor[P, 4]``): whole-body boxes xyxy of the projected meshes, not clipped;
      ``boxes_visible`` (``FloatTensor[P, 4]``): the box of each person's pixels in ``instance`` (NaN if none);
      ``labels`` (``Int64Tensor[P]``): :data:`PERSON_LABEL` (1, torchvision's convention);
    - ``ignore_boxes`` (``FloatTensor[G, 4]``): neither positive nor background (crowds, unlabelled persons, persons
      the augmentation dropped on the canvas), xyxy, not clipped;
    - ``global_orient`` (``FloatTensor[P, 3]``), ``body_pose`` (``FloatTensor[P, 69]``): axis-angle; ``betas``
      (``FloatTensor[P, 11]``); ``transl``, ``pelvis`` (``FloatTensor[P, 3]``); ``transl_canonical``,
      ``pelvis_canonical`` (``FloatTensor[P, 3]``): the same in the canonical camera ``K_canonical``
      (0 for persons without a translation); ``gender`` (``Int64Tensor[P]``, index into
      :data:`pmmd.record.GENDERS`); ``person_id`` (``IntTensor[P]``);
    - ``joints2d`` (``FloatTensor[P, J, 3]``: x, y, confidence) and ``joints3d`` (``FloatTensor[P, J3, 3]``) in
      the formats named by ``joints2d_format`` / ``joints3d_format`` (``str``), and the same in the common layout
      ``joints_common_format`` (``str``, docs/joints.md): ``joints2d_common`` / ``joints3d_common``
      (``FloatTensor[P, 108, 3]``, 0 where invalid) with ``joints2d_common_valid`` / ``joints3d_common_valid``
      (``BoolTensor[P, 108]``);
    - ``truncation``, ``occlusion`` (``FloatTensor[P]``, shares in [0, 1]); ``visible_pixels`` (``IntTensor[P]``);
      ``is_kid``, ``is_valid``, ``has_smpl``, ``has_transl``, ``has_joints2d``, ``has_joints3d``
      (``BoolTensor[P]``);
    - ``depth`` (``FloatTensor[H, W]``: body-surface z, 0 = background), ``instance`` (``UInt8Tensor[H, W]``:
      0 background, k + 1 person k, 255 a body that is not a target) and ``masks`` (``BoolTensor[P, H, W]``,
      ``instance == k + 1``);
    - ``valid`` (``BoolTensor[H, W]``: the pixel shows the stored image, False = padding) and ``valid_box``
      (``FloatTensor[4]``: the pixel-corner box of those pixels);
    - ``K``, ``K_canonical`` (``DoubleTensor[3, 3]``): the canvas intrinsics and the canonical camera (f0 = 1000 px,
      principal point at the canvas centre); ``image_size`` (``Int64Tensor[2]``: H, W);
    - ``index`` (``int``, the stored image), ``dataset`` (``str``) and ``augment`` (``dict``: everything that was
      applied, ``epoch`` included).

    With ``maps: deferred`` the target holds, instead of ``depth``, ``instance`` and ``masks``, what
    :class:`pmmd.augment.deferred.DeferredMaps` draws them from: ``deferred_order`` (``Int64Tensor[N]``: every body
    of the image in draw order), ``deferred_draw`` (``BoolTensor[N]``), ``deferred_truncation`` (``IntTensor[P]``),
    the other bodies' ``other_global_orient``, ``other_body_pose``, ``other_betas``, ``other_transl``,
    ``other_gender``, and where the image has them ``stored_unlabelled_mask`` (``BoolTensor[H, W]``) and
    ``stored_unlabelled_depth`` (``FloatTensor[H, W]``); ``visible_pixels`` is -1 and ``boxes_visible`` NaN until
    then.

    Args:
        shards: shard folders or files (:class:`pmmd.shards.ShardDataset`).
        config: an augmentation config dict, YAML path or name in ``pipelines/`` (default ``augment_step2``).
        seed: the seed of every sample's generator (default: the config's ``seed``).
        smpl_dir: the SMPL folder for shards made with real SMPL (default ``PMMD_SMPL_DIR``).
        allow_other_model: warn instead of refusing SMPL files other than the ones the shards were made with.
    """

    step = 2

    def __len__(self) -> int:
        return len(self.shards)

    def record(self, index: int) -> dict[str, Any]:
        e = self.epochs.next(index)
        rec = self.pipeline(self.shards[index], sample_rng(self.seed, e, index))
        rec["augment"]["epoch"] = e
        return rec

    def __getitem__(self, index: int):
        return to_target(self.record(index))


class Step1CropDataset(_Base):
    """One augmented square crop per stored person whose whole-body box is at least ``min_box_pixels`` (config)
    on its long side and in front of the camera (pipelines/augment_step1.yaml by default). Only labelled persons
    get a crop, each centred on its own whole-body box (:class:`pmmd.augment.SquareCrop`): an ignore region is
    never a crop's centre; it and the image's other persons are the crop's ignore regions.

    ``dataset[i]`` returns ``(image, target)`` with the keys, dtypes and units of :class:`Step2Dataset`'s, on the
    256 x 256 crop: P = 1 (the crop's person; the other bodies are instance 255 and, where their boxes overlap the
    crop, ``ignore_boxes``), ``index`` the stored image and ``augment["source_person"]`` the person's index in it.
    Arguments as :class:`Step2Dataset`'s (default config ``augment_step1``).
    """

    step = 1

    def _index(self) -> None:
        min_side = float(self.config.get("min_box_pixels", 8.0))
        items = []
        for k, path in enumerate(self.shards.paths):
            with open_shard(path) as f:  # checked against the recorded CRC-32 like every read of the dataset
                offs = read_dataset(f, S.D_PERSON_OFFSETS)
                box = read_dataset(f, f"{S.G_PERSONS}/bbox_body").astype(np.float64)
            side = np.maximum(box[:, 2] - box[:, 0], box[:, 3] - box[:, 1])
            ok = np.isfinite(side) & (side >= min_side)
            start = int(self.shards.starts[k])
            for j in range(len(offs) - 1):
                for q in range(int(offs[j]), int(offs[j + 1])):
                    if ok[q]:
                        items.append((start + j, q - int(offs[j])))
        self.items = np.asarray(items, np.int64).reshape(-1, 2)

    def __len__(self) -> int:
        return len(self.items)

    def record(self, index: int) -> dict[str, Any]:
        i, person = (int(v) for v in self.items[index])
        e = self.epochs.next(index)
        rec = self.pipeline(self.shards[i], sample_rng(self.seed, e, index, 1), focus=person)
        rec["augment"].update(source_person=person, epoch=e)
        return rec

    def __getitem__(self, index: int):
        return to_target(self.record(index))
