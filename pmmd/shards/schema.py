"""Shard layout (schema version 7): names, dtypes, codecs and the shard-level spec.

See docs/shard-format.md for the full description. Everything a reader or writer needs to agree on lives here.
"""

from __future__ import annotations

import hashlib
import json
import zlib
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from pmmd.record import PERSON_FIELDS

FORMAT = "pmmd-shard"
SCHEMA_VERSION = 7  # 2: person field joints3d_error, ShardSpec.selfcheck; 3: checksum sidecars, ledger sha256;
# 4: person fields box_source, pseudo_gt; 5: JPEGs one vlen element each (no 1 MiB-chunk dead tail), maps in the
# joint rle-planar codec (maps/packed), image-level ignore regions (images/ignore_boxes + ignore_offsets: a
# schema-4 reader, which would not see them and train on those regions as background, refuses these shards) and
# the person field reproj_error_box; 6: the person field bbox_body_flipped and images/unlabelled_pixels (what a loader
# needs to flip without posing, and to leave the maps undecoded when it re-renders them); 7: CRC-32 of every dataset
# and root attribute (attribute crc32) and of each image's JPEG and maps (images/crc32), checked by the reader on read
READABLE_SCHEMAS = (3, 4, 5, 6, 7)  # older versions the reader still reads; fields they lack get LEGACY_PERSON_DEFAULTS;
# 3 and 4 store the JPEGs as one flat blob and the maps as maps/depth + maps/instance (read as they are), and have
# no ignore regions; schema 3: every box from the mesh, no pseudo-GT; schema < 5: no box-unit self-check
LEGACY_PERSON_DEFAULTS = {"box_source": 0, "pseudo_gt": 0, "reproj_error_box": np.nan, "bbox_body_flipped": np.nan}
PERSON_FIELD_SINCE = {"box_source": 4, "pseudo_gt": 4, "reproj_error_box": 5, "bbox_body_flipped": 6}  # schema that added the field
SHARD_GLOB = "shard-*.h5"
SHARD_NAME_RE = r"shard-(\d{5,})\.h5"  # shard_name(i) = f"shard-{i:05d}.h5"
CHECKSUM_SUFFIX = ".sha256"  # shard-00007.h5.sha256, written before the shard is published
MANIFEST = "manifest.json"
LEDGER = "rejects.jsonl"
SOURCES = "sources.json"  # the inputs a conversion reads (root, annotation checksums); compared on every run
LOCK_PREFIX = ".pmmd-lock"  # .pmmd-lock.all / .pmmd-lock.part-i-of-N: the running converter's host and pid

# Depth maps are stored as uint16 millimetres; 0 = background, 65535 is never written.
DEPTH_SCALE = 0.001  # metres per stored unit
DEPTH_MAX_M = 65.534
# The knee of the measured size / PSNR table (docs/shard-format.md, "JPEG quality"): above 92 a dB costs ~2x the bytes.
DEFAULT_JPEG_QUALITY = 92
JPEG_BLOB_CHUNK = 1 << 20  # schemas 3-4: bytes per chunk of the flat JPEG blob array (up to 1 MiB of it unused)
JPEG_INDEX_CHUNK = 64  # schema 5: JPEGs per chunk of the vlen dataset's references (16 bytes each)
PACKED_CHUNK = 1 << 17  # schema 5: bytes per zstd chunk of maps/packed; each image starts on a chunk boundary
PACKED_ZSTD_LEVEL = 3  # measured (benchmarks/bench_maps.py): level 9 is ~5 % smaller and 4-5x slower to write

# HDF5 paths inside a shard.
G_IMAGES, G_MAPS, G_PERSONS, G_META = "images", "maps", "persons", "meta"
D_JPEG, D_JPEG_OFFSETS = "images/jpeg", "images/jpeg_offsets"
D_K, D_SIZE, D_SOURCE, D_PERSON_OFFSETS = "images/K", "images/image_size", "images/source", "images/person_offsets"
D_DEPTH, D_INSTANCE, D_MAP_OFFSETS = "maps/depth", "maps/instance", "maps/offsets"
D_PACKED, D_PACKED_LENGTHS = "maps/packed", "maps/lengths"  # rle-planar: image i's stream is packed[o[i]:o[i]+len[i]]
D_IGNORE_BOXES, D_IGNORE_OFFSETS = "images/ignore_boxes", "images/ignore_offsets"  # schema >= 5; else no boxes
D_UNLABELLED = "images/unlabelled_pixels"  # schema >= 6: instance-map pixels of id 255 per image (-1 read: unknown)
D_REJECTS = "meta/rejects"
# Schema >= 7: per image (N, 2) uint32, the CRC-32 of its JPEG bytes and of its map bytes as the reader reads them
# (maps/packed: the stream; maps/depth + maps/instance: the depth's uint16 then the instance's uint8 pixels).
D_CRC = "images/crc32"
A_CRC = "crc32"  # schema >= 7, root attribute: JSON {dataset path: CRC-32 of its content, "attrs": of the others}
CRC_SINCE = 7  # first schema with CRCs; older shards are checked against their sha256 sidecar instead

PACKED_CODEC = "rle-planar"  # depth + instance in one stream (pmmd.shards.mapcodec); set for both or neither
MAP_CODECS = (PACKED_CODEC, "zstd", "lz4", "none")  # the others: one map per dataset, one chunk per map (schemas 3-4)

# Person arrays store bools as HDF5 enums (h5py's default), everything else with record.py's dtype.
PERSON_DTYPES = {f.name: np.dtype(f.dtype) for f in PERSON_FIELDS}

# Converter self-check figures: manifest ``selfcheck`` key -> per-person field summarised there by merge.
SELFCHECK_FIELDS = {"reproj_error_px": "reproj_error", "joints3d_error_m": "joints3d_error",
                    "reproj_error_box": "reproj_error_box"}
SELFCHECK_STATS = ("count", "mean", "median", "p90", "max")


def map_filter(codec: str) -> dict[str, Any]:
    """h5py ``create_dataset`` keyword arguments for a per-pixel map codec."""
    import hdf5plugin

    if codec == "zstd":
        return dict(hdf5plugin.Zstd(clevel=3))
    if codec == "lz4":
        return dict(hdf5plugin.LZ4())
    if codec == "none":
        return {}
    if codec == PACKED_CODEC:
        return dict(hdf5plugin.Zstd(clevel=PACKED_ZSTD_LEVEL))
    raise ValueError(f"unknown map codec {codec!r}; expected one of {MAP_CODECS}")


def encode_depth(depth: np.ndarray) -> np.ndarray:
    """float32 metres -> uint16 millimetres (round half to even); ValueError where it cannot be stored."""
    from pmmd.shards.mapcodec_kernel import depth_to_mm  # numba, loaded on first use

    d = np.asarray(depth, dtype=np.float32)
    mm = np.empty(d.shape, np.uint16)
    if depth_to_mm(np.ascontiguousarray(d).reshape(-1), mm.reshape(-1), DEPTH_MAX_M):  # one pass, no temporaries
        return mm
    if not np.all(np.isfinite(d)):  # which rule it breaks, for the message
        raise ValueError("depth map holds NaN or inf (background must be 0)")
    lo, hi = float(d.min(initial=0.0)), float(d.max(initial=0.0))
    if lo < 0:
        raise ValueError(f"depth map holds a negative depth ({lo:.4f} m)")
    if hi > DEPTH_MAX_M:
        raise ValueError(f"depth {hi:.3f} m exceeds the storable maximum {DEPTH_MAX_M} m (uint16 millimetres)")
    mm = np.rint(d * np.float32(1000.0))
    if np.any((mm == 0) & (d > 0)):
        raise ValueError("depth map holds a positive depth below 0.5 mm, which would read back as background")
    return mm.astype(np.uint16)


def decode_depth(mm: np.ndarray) -> np.ndarray:
    """uint16 millimetres -> float32 metres."""
    return np.multiply(mm, np.float32(DEPTH_SCALE), dtype=np.float32)


def canonical_json(obj: Any) -> str:
    """JSON with sorted keys and no whitespace, so equal content gives equal bytes."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


def crc32_of(value: Any) -> int:
    """CRC-32 (zlib) of a dataset's content as the reader gets it: an array's bytes in its stored dtype, C order;
    a string's UTF-8; a list of strings' canonical JSON."""
    if isinstance(value, str):
        return zlib.crc32(value.encode("utf-8"))
    if isinstance(value, list):
        return zlib.crc32(canonical_json(value).encode("utf-8"))
    return zlib.crc32(np.ascontiguousarray(value).data)


def attrs_crc32(attrs: Mapping[str, Any]) -> int:
    """CRC-32 of a shard's root attributes other than :data:`A_CRC` (the canonical JSON of their Python values)."""
    plain = {k: v.item() if isinstance(v, np.generic) else v for k, v in attrs.items() if k != A_CRC}
    return crc32_of(canonical_json(plain))


@dataclass(frozen=True)
class ShardSpec:
    """Shard-level attributes shared by every shard of one conversion (one dataset split).

    ``body_model`` identifies the body model the parameters were fitted / checked with: a dict with at least
    ``name``, ``sha256`` (of the model file) and ``standin`` (True for a stand-in, not the licensed model).
    ``options`` is free-form JSON recorded in every shard and the manifest. ``selfcheck`` describes the converter's
    self-check figures (what is compared, thresholds); merge copies it into the manifest's ``selfcheck``, where
    an entry named like a figure of :data:`SELFCHECK_FIELDS` (a dict) is added to that figure's statistics.
    """

    dataset: str
    split: str
    joints2d_format: str
    joints3d_format: str
    num_joints2d: int
    num_joints3d: int
    jpeg_quality: int = DEFAULT_JPEG_QUALITY
    max_long_side: int | None = 1280
    depth_codec: str = PACKED_CODEC  # measured: benchmarks/bench_maps.py, docs/shard-format.md "Maps"
    instance_codec: str = PACKED_CODEC
    options: dict = field(default_factory=dict)
    body_model: dict | None = None
    selfcheck: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not (1 <= int(self.jpeg_quality) <= 100):
            raise ValueError(f"jpeg_quality must be in 1..100, got {self.jpeg_quality}")
        for name in ("depth_codec", "instance_codec"):
            if getattr(self, name) not in MAP_CODECS:
                raise ValueError(f"{name} must be one of {MAP_CODECS}, got {getattr(self, name)!r}")
        if (self.depth_codec == PACKED_CODEC) != (self.instance_codec == PACKED_CODEC):
            raise ValueError(f"{PACKED_CODEC!r} codes depth and instance together: set it for both or neither")
        if self.num_joints2d < 0 or self.num_joints3d < 0:
            raise ValueError("joint counts must be >= 0")
        if self.body_model is not None:
            missing = {"name", "sha256", "standin"} - set(self.body_model)
            if missing:
                raise ValueError(f"body_model lacks {sorted(missing)}")
            if not isinstance(self.body_model["standin"], bool):
                raise ValueError("body_model['standin'] must be a bool")
        canonical_json(self.options)  # must be JSON-serialisable
        canonical_json(self.selfcheck)
        for key in SELFCHECK_FIELDS:
            desc = self.selfcheck.get(key, {})
            if not isinstance(desc, dict) or set(desc) & set(SELFCHECK_STATS):
                raise ValueError(f"selfcheck[{key!r}] must be a dict describing the figure, without the keys "
                                 f"{SELFCHECK_STATS} (merge computes those)")

    def to_json(self) -> str:
        return canonical_json(asdict(self))

    @classmethod
    def from_json(cls, text: str) -> "ShardSpec":
        return cls(**json.loads(text))

    def sha256(self) -> str:
        return hashlib.sha256(self.to_json().encode()).hexdigest()
