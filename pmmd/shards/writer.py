"""``ShardWriter``: stream records and rejects into one HDF5 shard, made visible atomically on ``close``."""

from __future__ import annotations

import errno
import os
import zlib
from collections import Counter
from pathlib import Path
from typing import Any

import cv2
import h5py
import hdf5plugin  # noqa: F401  (registers the HDF5 codecs of the shards' maps)
import numpy as np

import pmmd
from pmmd.record import (INSTANCE_UNLABELLED, PERSON_FIELD_NAMES, ignore_boxes, num_persons, person_shape,
                         validate_record)
from pmmd.shards import schema as S
from pmmd.shards.files import GuardedFile, publish_new, sha256_file, temp_path_for, write_checksum
from pmmd.shards.ledger import Reject, unmarked_persons
from pmmd.shards.mapcodec import encode_maps

JPEG_READ_FLAGS = cv2.IMREAD_COLOR | cv2.IMREAD_IGNORE_ORIENTATION
ACTIVE_TEMPS: set[Path] = set()  # temporary files this process is writing (removed if its parent dies)


# libjpeg writes RGB itself where OpenCV has the flag (4.10+): the same pixels as BGR + cvtColor, one pass less
_RGB_FLAG = getattr(cv2, "IMREAD_COLOR_RGB", None)


def decode_jpeg(buf: bytes | np.ndarray) -> np.ndarray:
    """JPEG bytes -> H x W x 3 uint8 RGB (EXIF orientation ignored: the raw pixel grid)."""
    data = np.frombuffer(buf, np.uint8)
    if _RGB_FLAG is not None:
        rgb = cv2.imdecode(data, _RGB_FLAG | cv2.IMREAD_IGNORE_ORIENTATION)
        if rgb is None:
            raise ValueError("JPEG does not decode")
        return rgb
    bgr = cv2.imdecode(data, JPEG_READ_FLAGS)
    if bgr is None:
        raise ValueError("JPEG does not decode")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB, dst=bgr)


def encode_jpeg(image: np.ndarray, quality: int) -> bytes:
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(image, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise ValueError("cv2.imencode failed")
    return buf.tobytes()


class ShardWriter:
    """Write one shard: ``add(record_or_reject)`` repeatedly, then ``close()`` (or use as a context manager).

    Records follow ``pmmd.record``; a record may carry ``image_jpeg`` (bytes of a JPEG that decodes to exactly the
    stored image), stored as is. Nothing appears at ``path`` until ``close`` has written, fsync'd and renamed the
    temporary file; an exception inside the ``with`` block deletes the temporary file instead.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        spec: S.ShardSpec,
        *,
        unit_index: int = 0,
        num_units: int = 1,
        units_sha256: str = "",
        unit_label: str = "",
    ) -> None:
        self.path = Path(path)
        self.spec = spec
        self._unit = dict(index=int(unit_index), num_units=int(num_units), units_sha256=units_sha256, label=unit_label)
        self._tmp = temp_path_for(self.path)
        ACTIVE_TEMPS.add(self._tmp)
        self._raw = GuardedFile(self._tmp)
        self._f: h5py.File | None = h5py.File(self._raw, "w")
        # One vlen element per JPEG: each is its own heap object of its exact size (no dead chunk tail).
        self._jpeg = self._f.create_dataset(
            S.D_JPEG, shape=(0,), maxshape=(None,), dtype=h5py.vlen_dtype(np.uint8), chunks=(S.JPEG_INDEX_CHUNK,)
        )
        self._packed = spec.depth_codec == S.PACKED_CODEC
        self._depth: h5py.Dataset | None = None  # maps/packed for rle-planar, else maps/depth
        self._instance: h5py.Dataset | None = None
        self._map_lengths: list[int] = []
        self._map_chunk = 0
        self._map_offsets: list[int] = []
        self._map_len = 0
        self._K: list[np.ndarray] = []
        self._size: list[np.ndarray] = []
        self._source: list[str] = []
        self._source_set: set[str] = set()
        self._person_offsets = [0]
        self._ignore: list[np.ndarray] = []
        self._unlabelled: list[int] = []
        self._crc: list[tuple[int, int]] = []  # per image: CRC-32 of its JPEG and of its map bytes
        self._persons: dict[str, list[np.ndarray]] = {k: [] for k in PERSON_FIELD_NAMES}
        self._rejects: list[Reject] = []
        self.closed = False

    # ------------------------------------------------------------------ adding
    def add(self, item: dict[str, Any] | Reject) -> None:
        """Write a record or note a reject."""
        if isinstance(item, Reject):
            self.reject(item)
        elif isinstance(item, dict):
            self.write(item)
        else:
            raise TypeError(f"expected a record dict or a Reject, got {type(item).__name__}")

    def reject(self, reject: Reject) -> None:
        self._check_open()
        self._rejects.append(reject)

    def write(self, record: dict[str, Any]) -> None:
        """Validate and append one record."""
        self._check_open()
        jpeg, record = self._jpeg_bytes(record)
        validate_record(record)
        sp = self.spec
        src = record["source"]
        for key in ("dataset", "split"):
            if record[key] != getattr(sp, key):
                raise ValueError(f"{src}: record {key} {record[key]!r} != shard {key} {getattr(sp, key)!r}")
        p = num_persons(record)
        j2, j3 = np.asarray(record["joints2d"]).shape[1], np.asarray(record["joints3d"]).shape[1]
        if (j2, j3) != (sp.num_joints2d, sp.num_joints3d):
            raise ValueError(f"{src}: joints2d/joints3d have J={j2}, J3={j3}; the shard has {sp.num_joints2d}, {sp.num_joints3d}")
        h, w = (int(v) for v in record["image_size"])
        if sp.max_long_side is not None and max(h, w) > sp.max_long_side:
            raise ValueError(f"{src}: stored long side {max(h, w)} exceeds max_long_side {sp.max_long_side}")
        if src in self._source_set:
            raise ValueError(f"{src}: written twice to one shard")
        depth_mm = S.encode_depth(record["depth"])
        if jpeg is None:
            jpeg = encode_jpeg(np.ascontiguousarray(record["image"]), sp.jpeg_quality)

        n0 = len(self._source)
        self._jpeg.resize((n0 + 1,))
        self._jpeg[n0] = np.frombuffer(jpeg, np.uint8)
        if self._packed:
            stream = encode_maps(depth_mm, np.asarray(record["instance"]))
            self._append_packed(stream)
            maps_crc = zlib.crc32(stream)
        else:
            inst = np.ascontiguousarray(record["instance"], np.uint8).ravel()
            self._append_maps(depth_mm.ravel(), inst)
            maps_crc = zlib.crc32(inst, zlib.crc32(depth_mm.ravel()))
        self._raise_write_error()
        self._crc.append((zlib.crc32(jpeg), maps_crc))
        self._K.append(np.asarray(record["K"], np.float64))
        self._size.append(np.asarray(record["image_size"], np.int32))
        self._source.append(src)
        self._source_set.add(src)
        self._person_offsets.append(self._person_offsets[-1] + p)
        self._ignore.append(ignore_boxes(record))
        self._unlabelled.append(int(np.count_nonzero(np.asarray(record["instance"]) == INSTANCE_UNLABELLED)))
        for k in PERSON_FIELD_NAMES:
            self._persons[k].append(np.asarray(record[k]))

    def _jpeg_bytes(self, record: dict[str, Any]) -> tuple[bytes | None, dict[str, Any]]:
        """The pass-through JPEG (checked to decode to the record's image), and a record holding ``image``."""
        if "image_jpeg" not in record:
            return None, record
        jpeg = bytes(record["image_jpeg"])
        decoded = decode_jpeg(jpeg)
        if "image" in record and not np.array_equal(np.asarray(record["image"]), decoded):
            raise ValueError(f"{record.get('source')}: image_jpeg does not decode to the record's image")
        return jpeg, {**record, "image": decoded}

    def _append_maps(self, depth: np.ndarray, instance: np.ndarray) -> None:
        # The chunk length is the first map's pixel count, so with one resolution per shard a map is one chunk.
        if self._depth is None:
            self._map_chunk = int(depth.size) or 1
            self._depth, self._instance = self._create_maps(self._map_chunk)
        self._append_padded(((self._depth, depth), (self._instance, instance)))

    def _append_packed(self, stream: np.ndarray) -> None:
        if self._depth is None:
            self._create_packed()
        self._map_lengths.append(int(stream.size))
        self._append_padded(((self._depth, stream),))

    def _append_padded(self, pairs) -> None:
        # Each image's map data starts on a chunk boundary and fills whole chunks (zero padded: the padding of a
        # compressed chunk costs a few bytes), so reading one image decompresses only its own chunk(s).
        c, size = self._map_chunk, pairs[0][1].size
        n = max(1, -(-size // c)) * c
        start = self._map_len
        self._map_offsets.append(start)
        self._map_len = start + n
        for ds, arr in pairs:
            if arr.size != n:
                arr = np.concatenate([arr, np.zeros(n - arr.size, arr.dtype)])
            ds.resize((self._map_len,))
            ds[start:] = arr

    def _create_packed(self) -> None:
        self._map_chunk = S.PACKED_CHUNK
        self._depth = self._f.create_dataset(S.D_PACKED, shape=(0,), maxshape=(None,), dtype=np.uint8,
                                             chunks=(S.PACKED_CHUNK,), **S.map_filter(S.PACKED_CODEC))

    def _create_maps(self, chunk: int) -> tuple[h5py.Dataset, h5py.Dataset]:
        kw = dict(shape=(0,), maxshape=(None,), chunks=(chunk,))
        depth = self._f.create_dataset(S.D_DEPTH, dtype=np.uint16, **kw, **S.map_filter(self.spec.depth_codec))
        inst = self._f.create_dataset(S.D_INSTANCE, dtype=np.uint8, **kw, **S.map_filter(self.spec.instance_codec))
        return depth, inst

    # ---------------------------------------------------------------- finishing
    def counts(self) -> dict[str, int]:
        """Seen / written / rejected counts so far (the counting rule of docs/shard-format.md)."""
        img_rej = [r for r in self._rejects if r.person_id is None]
        per_rej = [r for r in self._rejects if r.person_id is not None]
        c = dict(
            images_written=len(self._source),
            images_rejected=len(img_rej),
            persons_written=int(self._person_offsets[-1]),
            persons_rejected=len(per_rej),
            persons_in_rejected_images=sum(r.num_persons for r in img_rej),
        )
        c["images_seen"] = c["images_written"] + c["images_rejected"]
        c["persons_seen"] = c["persons_written"] + c["persons_rejected"] + c["persons_in_rejected_images"]
        return c

    def _check_rejects(self) -> None:
        written = self._source_set
        rejected = Counter(r.source for r in self._rejects if r.person_id is None)
        dup = written.intersection(rejected) | {s for s, c in rejected.items() if c > 1}
        if dup:
            raise ValueError(f"images both written and rejected, or rejected twice: {sorted(dup)[:5]}")
        known = written | set(rejected)
        orphans = sorted({r.source for r in self._rejects if r.person_id is not None} - known)
        if orphans:
            raise ValueError(f"person rejects for images neither written nor rejected: {orphans[:5]}")
        bad = unmarked_persons((r.to_dict() for r in self._rejects), dict(zip(self._source, self._ignore)))
        if bad:
            raise ValueError(f"{len(bad)} rejected person(s) of written images without their mark "
                             f"(docs/shard-format.md, 'Rejected persons'): {'; '.join(bad[:3])}")

    def close(self) -> dict[str, int]:
        """Finish the shard: write index arrays and attributes, fsync, write its checksum sidecar, publish it under
        its final name (never replacing an existing file). Returns ``counts()``. On any failure (a full disk, a file
        of that name appearing) the temporary file is removed and the error raised."""
        self._check_open()
        try:
            counts = self._finish()
        except BaseException:
            self.abort()
            raise
        self.closed = True
        return counts

    def _finish(self) -> dict[str, int]:
        self._check_rejects()
        f, sp = self._f, self.spec
        n = len(self._source)
        if self._depth is None:
            self._create_packed() if self._packed else self._create_maps(1)
        crcs: dict[str, int] = {}

        def put(name: str, data, **kw) -> None:
            """Create dataset ``name`` and note the CRC-32 of what the reader will read back."""
            ds = f.create_dataset(name, data=data, **kw)
            value = ds[()]
            if h5py.check_string_dtype(ds.dtype):
                value = ds.asstr()[()]
                value = value if isinstance(value, str) else list(value)
            crcs[name] = S.crc32_of(value)

        put(S.D_MAP_OFFSETS, np.asarray(self._map_offsets, np.int64).reshape(n))
        if self._packed:
            put(S.D_PACKED_LENGTHS, np.asarray(self._map_lengths, np.int64).reshape(n))
        put(S.D_K, np.asarray(self._K, np.float64).reshape(n, 3, 3))
        put(S.D_SIZE, np.asarray(self._size, np.int32).reshape(n, 2))
        put(S.D_SOURCE, np.asarray(self._source, dtype=object), dtype=h5py.string_dtype())
        put(S.D_PERSON_OFFSETS, np.asarray(self._person_offsets, np.int64))
        put(S.D_IGNORE_OFFSETS, np.cumsum([0] + [len(b) for b in self._ignore]).astype(np.int64))
        put(S.D_IGNORE_BOXES, np.concatenate([np.zeros((0, 4), np.float32)] + self._ignore))
        put(S.D_UNLABELLED, np.asarray(self._unlabelled, np.int64).reshape(n))
        put(S.D_CRC, np.asarray(self._crc, np.uint32).reshape(n, 2))
        for k in PERSON_FIELD_NAMES:
            shape = (0,) + person_shape(k, sp.num_joints2d, sp.num_joints3d)
            parts = self._persons[k]
            data = np.concatenate(parts, axis=0) if parts else np.zeros(shape, S.PERSON_DTYPES[k])
            put(f"{S.G_PERSONS}/{k}", data.astype(S.PERSON_DTYPES[k], copy=False))
        put(S.D_REJECTS, S.canonical_json([r.to_dict() for r in self._rejects]), dtype=h5py.string_dtype())
        counts = self.counts()
        attrs = dict(
            format=S.FORMAT,
            schema_version=S.SCHEMA_VERSION,
            pmmd_version=pmmd.__version__,
            dataset=sp.dataset,
            split=sp.split,
            joints2d_format=sp.joints2d_format,
            joints3d_format=sp.joints3d_format,
            num_joints2d=sp.num_joints2d,
            num_joints3d=sp.num_joints3d,
            num_images=n,
            num_persons=counts["persons_written"],
            map_chunk=self._map_chunk,
            spec=sp.to_json(),
            unit=S.canonical_json(self._unit),
            counts=S.canonical_json(counts),
        )
        crcs["attrs"] = S.attrs_crc32(attrs)
        attrs[S.A_CRC] = S.canonical_json(crcs)
        for k, v in attrs.items():
            f.attrs[k] = v
        f.close()
        self._f = None
        self._raw.close()
        self._raise_write_error()
        if self.path.exists():
            raise FileExistsError(errno.EEXIST, "refusing to replace a file pmmd did not publish", str(self.path))
        write_checksum(self.path, sha256_file(self._tmp))
        publish_new(self._tmp, self.path)
        ACTIVE_TEMPS.discard(self._tmp)
        return counts

    def _raise_write_error(self) -> None:
        """Raise the first failed write of the temporary file (kept by :class:`GuardedFile`), naming the shard."""
        e = self._raw.error
        if e is not None:
            raise OSError(e.errno, f"{e.strerror or e} while writing {self.path.name}", str(self.path.parent))

    def abort(self) -> None:
        """Drop the temporary file; nothing is published."""
        try:
            if self._f is not None:
                self._f.close()
        finally:
            self._f = None
            self._raw.close()
            self._tmp.unlink(missing_ok=True)
            ACTIVE_TEMPS.discard(self._tmp)
            self.closed = True

    def _check_open(self) -> None:
        if self._f is None:
            raise RuntimeError("ShardWriter is closed")

    def __enter__(self) -> "ShardWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None:
            self.abort()
        elif not self.closed:
            self.close()
