"""``ShardDataset``: random access over one or more shard folders / files.

Handles are opened lazily per process (re-opened after a fork, dropped on pickling), so one instance can be handed
to DataLoader workers under fork or spawn. Each shard's index and person arrays are read once per process, on first
touch; a sample then reads only its JPEG and the chunk(s) of its maps.

Everything read is checked against what the writer recorded: in schema >= 7 shards the CRC-32 of the root
attributes (at every open), of each dataset (when it is read) and of each image's JPEG and maps (at every read); a
shard of an older schema is hashed once per process at construction and compared with its sha256 sidecar (or its
manifest entry). A mismatch is a :class:`ShardError` naming the shard (docs/shard-format.md, "Checksums").
"""

from __future__ import annotations

import contextlib
import functools
import json
import os
import zlib
from collections import OrderedDict
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator, Sequence

import h5py
import hdf5plugin  # noqa: F401  (registers the HDF5 codecs of the shards' maps)
import numpy as np

from pmmd.io import sha256_cached
from pmmd.record import PERSON_FIELD, PERSON_FIELD_NAMES
from pmmd.shards import schema as S
from pmmd.shards.files import read_checksum
from pmmd.shards.mapcodec import decode_maps
from pmmd.shards.writer import decode_jpeg


class ShardError(ValueError):
    """A shard folder or file that cannot be read as asked; the message names the file."""


def find_shard_sets(paths: str | os.PathLike | Sequence[str | os.PathLike]) -> list[tuple[Path, list[Path], bool]]:
    """(folder, shard files, whole folder?) for every folder holding shards under ``paths`` (searched
    recursively); a .h5 is its own set."""
    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    sets = []
    for p in map(Path, paths):
        if p.is_file():
            sets.append((p.parent, [p], False))
        elif p.is_dir():
            for root, dirs, _ in sorted(os.walk(p)):
                dirs.sort()
                files = sorted(Path(root).glob(S.SHARD_GLOB))
                if files:
                    sets.append((Path(root), files, True))
        else:
            raise FileNotFoundError(f"no shard file or folder at {p}")
    if not sets:
        raise FileNotFoundError(f"no {S.SHARD_GLOB} under {[str(p) for p in paths]}")
    return sets


def read_listing(folder: Path, files: list[Path], allow_unmerged: bool = False) -> dict[str, dict[str, Any]]:
    """The manifest's entry per shard file of ``folder`` after checking the folder is a merged output whose shards
    are all there and all listed ({} for an unmerged folder with ``allow_unmerged``)."""
    mpath = folder / S.MANIFEST
    if not mpath.exists():
        if allow_unmerged:
            return {}
        raise ShardError(f"{folder}: no {S.MANIFEST}, so not a finished conversion (an unmerged part output?); run "
                         f"`python -m pmmd.shards merge {folder}` once every part has finished, or pass "
                         f"allow_unmerged=True to read the shards that are there")
    try:
        listed = {e["file"]: e for e in json.loads(mpath.read_text(encoding="utf-8"))["shards"]}
    except (ValueError, KeyError, TypeError) as e:
        raise ShardError(f"{mpath}: not a pmmd manifest ({e})") from None
    names = {p.name for p in files}
    missing = sorted(set(listed) - names)
    if missing:
        raise ShardError(f"{folder}: {len(missing)} of {len(listed)} shards listed in {S.MANIFEST} are missing: "
                         f"{', '.join(missing[:5])}{' ...' if len(missing) > 5 else ''}")
    extra = sorted(names - set(listed))
    if extra:
        raise ShardError(f"{folder}: shard files not listed in {S.MANIFEST}: {', '.join(extra[:5])}"
                         f"{' ...' if len(extra) > 5 else ''} (left from another run?)")
    return listed


def shard_files(paths: str | os.PathLike | Sequence[str | os.PathLike], *, allow_unmerged: bool = False,
                recursive: bool = False, listing: dict[Path, dict[str, Any]] | None = None) -> list[Path]:
    """Shard files named by ``paths``: folders (their ``shard-*.h5``, sorted) and single ``.h5`` files, in order.

    A folder must be a merged output (manifest present, every listed shard there and no others) unless
    ``allow_unmerged``. A folder holding no shards is an error, also when output folders lie below it, unless
    ``recursive`` (then every shard folder below it is read). ``listing`` (if given) receives the manifest entry
    of each file.
    """
    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_file():
            out.append(p)
            continue
        if not p.is_dir():
            raise FileNotFoundError(f"no shard file or folder at {p}")
        files = sorted(p.glob(S.SHARD_GLOB))
        sets = [(p, files)] if files else []
        if not files:
            below = [(f, fs) for f, fs, _ in find_shard_sets(p)] if any(p.rglob(S.SHARD_GLOB)) else []
            if not below:
                raise FileNotFoundError(f"no shards in {p} (no {S.SHARD_GLOB} in it or below it)")
            if not recursive:
                names = ", ".join(str(f.relative_to(p)) for f, _ in below[:3]) + (" ..." if len(below) > 3 else "")
                raise FileNotFoundError(f"{p} holds no shards itself but {len(below)} shard folder(s) below it "
                                        f"({names}): pass those folders, or recursive=True to read them all")
            sets = below
        for folder, fs in sets:
            listed = read_listing(folder, fs, allow_unmerged)
            if listing is not None:
                listing.update({f: listed[f.name] for f in fs if f.name in listed})
            out.extend(fs)
    return out


def open_shard(path: str | os.PathLike) -> h5py.File:
    """Open a shard read-only (no HDF5 file locking: shards are immutable once published); errors name the file."""
    try:
        f = h5py.File(path, "r", locking=False)
    except (OSError, ValueError) as e:
        raise ShardError(f"{path}: not a readable HDF5 file (truncated or damaged?): {str(e).splitlines()[0][:200]}") \
            from None
    if f.attrs.get("format") != S.FORMAT:
        f.close()
        raise ShardError(f"{path} is not a pmmd shard")
    v = int(f.attrs["schema_version"])
    if v not in S.READABLE_SCHEMAS:
        f.close()
        raise ShardError(f"{path}: schema version {v}, this reader reads {', '.join(map(str, S.READABLE_SCHEMAS))};"
                         " convert again")
    if v >= S.CRC_SINCE:
        try:
            recorded = recorded_crcs(f)["attrs"]
        except ShardError:
            f.close()
            raise
        if S.attrs_crc32(f.attrs) != recorded:
            f.close()
            raise ShardError(f"{path}: root attributes: {_CHANGED}")
    return f


_CHANGED = "CRC-32 differs from the one recorded when the shard was written (corrupted or modified)"


def recorded_crcs(f: h5py.File) -> dict[str, int] | None:
    """The CRC-32 per dataset path (and ``attrs``) recorded by the writer of a schema >= 7 shard; None for an older
    shard. ShardError if the record is missing or not readable."""
    if int(f.attrs["schema_version"]) < S.CRC_SINCE:
        return None
    try:
        crcs = json.loads(f.attrs[S.A_CRC])
        if not isinstance(crcs, dict) or not all(isinstance(v, int) for v in crcs.values()):
            raise ValueError("not a JSON object of integers")
    except KeyError:
        raise ShardError(f"{f.filename}: lacks its {S.A_CRC} attribute (schema >= {S.CRC_SINCE})") from None
    except (ValueError, TypeError) as e:
        raise ShardError(f"{f.filename}: its {S.A_CRC} attribute does not read ({e}): corrupted?") from None
    return crcs


def read_dataset(f: h5py.File, name: str, crcs: dict[str, int] | None = None) -> Any:
    """Dataset ``name`` whole: an array, or for string datasets a str (scalar) or list of str; checked against its
    recorded CRC-32 (``crcs``, :func:`recorded_crcs`, read here when not given; schema >= 7). ShardError naming the
    shard and the dataset on a mismatch."""
    ds = f[name]
    if h5py.check_string_dtype(ds.dtype):
        value = ds.asstr()[()]
        value = value if isinstance(value, str) else list(value)
    else:
        value = ds[()]
    crcs = recorded_crcs(f) if crcs is None else crcs
    if crcs is not None and (name not in crcs or S.crc32_of(value) != crcs[name]):
        why = "no CRC-32 recorded for it" if name not in crcs else _CHANGED
        raise ShardError(f"{f.filename}: {name}: {why}")
    return value


def read_rejects(f: h5py.File) -> list[dict[str, Any]]:
    """A shard's rejects (``meta/rejects``), checked like :func:`read_dataset`."""
    return json.loads(read_dataset(f, S.D_REJECTS))


def check_sha256(paths: Sequence[Path], listing: dict[Path, dict[str, Any]] | None = None) -> None:
    """Compare each shard's sha256 (hashed once per process per unchanged file, in threads) with its sidecar, else
    its manifest entry in ``listing``; a shard with neither is not checked. ShardError naming the first bad one."""
    def one(p: Path) -> str | None:
        try:
            want = read_checksum(p)
        except ValueError as e:
            return str(e)
        want = want or (listing or {}).get(p, {}).get("sha256")
        if want is not None and sha256_cached(p) != want:
            return f"{p}: sha256 differs from the checksum recorded when it was written (corrupted or modified)"
        return None

    if not paths:
        return
    with ThreadPoolExecutor(max(1, min(8, len(paths), os.cpu_count() or 1))) as pool:
        bad = [m for m in pool.map(one, paths) if m]
    if bad:
        more = f" (and {len(bad) - 1} more shard(s))" if len(bad) > 1 else ""
        raise ShardError(bad[0] + more)


def shard_attrs(f: h5py.File) -> dict[str, Any]:
    """A shard's root attributes as Python values (JSON attributes parsed)."""
    out: dict[str, Any] = {}
    for k, v in f.attrs.items():
        v = v.item() if isinstance(v, np.generic) else v
        out[k] = json.loads(v) if k in ("spec", "unit", "counts") else v
    return out


@dataclass
class _Shard:
    """One shard's per-process state: the open file, its blob datasets and everything read once."""

    file: h5py.File | None
    attrs: dict[str, Any]
    K: np.ndarray
    image_size: np.ndarray
    source: list[str]
    person_offsets: np.ndarray
    jpeg_offsets: np.ndarray | None  # schemas 3-4 (flat JPEG blob); None: one vlen element per JPEG
    map_offsets: np.ndarray
    map_lengths: np.ndarray | None  # rle-planar streams (maps/packed); None: maps/depth + maps/instance
    persons: dict[str, np.ndarray]
    ignore_offsets: np.ndarray
    ignore_boxes: np.ndarray
    unlabelled: np.ndarray  # (N,) instance pixels of id 255 per image; -1: unknown (schema < 6)
    crc: np.ndarray | None = None  # (N, 2) uint32 CRC-32 of each image's JPEG and maps; None: schema < 7
    blobs: dict[str, h5py.Dataset] | None = None

    def datasets(self) -> dict[str, h5py.Dataset]:
        """The blob datasets of the open file (looked up once per open: an HDF5 name lookup is not free)."""
        if self.blobs is None:
            maps = (S.D_PACKED,) if self.map_lengths is not None else (S.D_DEPTH, S.D_INSTANCE)
            self.blobs = {k: self.file[k] for k in (S.D_JPEG,) + maps}
        return self.blobs

    def _check(self, j: int, what: str, col: int, *parts: np.ndarray) -> None:
        """ShardError unless the CRC-32 of ``parts`` (bytes in order) is image ``j``'s recorded one (column ``col``
        of :attr:`crc`); nothing to check without it."""
        if self.crc is None:
            return
        crc = 0
        for a in parts:
            crc = zlib.crc32(a, crc)
        if crc != int(self.crc[j, col]):
            raise ShardError(f"{self.file.filename}: image {j}'s {what}: {_CHANGED}")

    def jpeg(self, j: int) -> np.ndarray:
        """Image ``j``'s JPEG bytes (uint8), checked against its CRC-32 (schema >= 7)."""
        ds = self.datasets()[S.D_JPEG]
        if self.jpeg_offsets is None:
            blob = np.asarray(ds[j], np.uint8)
            self._check(j, "JPEG", 0, blob)
            return blob
        b0, b1 = int(self.jpeg_offsets[j]), int(self.jpeg_offsets[j + 1])
        blob = np.empty(b1 - b0, np.uint8)
        if b1 > b0:
            ds.read_direct(blob, np.s_[b0:b1])
        return blob

    def maps(self, j: int, metres: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Image ``j``'s (depth, instance): depth float32 metres (``metres``) or uint16 millimetres; the stored bytes
        checked against their CRC-32 before decoding (schema >= 7)."""
        h, w = (int(v) for v in self.image_size[j])
        blobs, o = self.datasets(), int(self.map_offsets[j])
        if self.map_lengths is not None:
            stream = np.empty(int(self.map_lengths[j]), np.uint8)
            blobs[S.D_PACKED].read_direct(stream, np.s_[o : o + stream.size])
            self._check(j, "maps", 1, stream)
            return decode_maps(stream, h, w, metres=metres)
        mm = np.empty(h * w, np.uint16)
        blobs[S.D_DEPTH].read_direct(mm, np.s_[o : o + h * w])
        inst = np.empty(h * w, np.uint8)
        blobs[S.D_INSTANCE].read_direct(inst, np.s_[o : o + h * w])
        self._check(j, "maps", 1, mm, inst)
        return (S.decode_depth(mm) if metres else mm).reshape(h, w), inst.reshape(h, w)


def load_shard_index(f: h5py.File) -> _Shard:
    """Read a shard's image index and all its person arrays (each checked against its CRC-32, schema >= 7)."""
    crcs = recorded_crcs(f)
    read = functools.partial(read_dataset, f, crcs=crcs)
    return _Shard(
        file=f,
        attrs=shard_attrs(f),
        K=read(S.D_K),
        image_size=read(S.D_SIZE),
        source=read(S.D_SOURCE),
        person_offsets=read(S.D_PERSON_OFFSETS),
        jpeg_offsets=read(S.D_JPEG_OFFSETS) if S.D_JPEG_OFFSETS in f else None,
        map_offsets=read(S.D_MAP_OFFSETS),
        map_lengths=read(S.D_PACKED_LENGTHS) if S.D_PACKED_LENGTHS in f else None,
        persons=read_persons(f, crcs),
        unlabelled=read_unlabelled(f, crcs),
        crc=_image_crcs(f, crcs),
        **read_ignore(f, crcs),
    )


def _image_crcs(f: h5py.File, crcs: dict[str, int] | None) -> np.ndarray | None:
    """(N, 2) uint32 per-image CRC-32 of the JPEG and the maps (schema >= 7), None for older shards."""
    if crcs is None:
        return None
    n = int(f.attrs["num_images"])
    if S.D_CRC not in f:
        raise ShardError(f"{f.filename}: lacks {S.D_CRC}")
    a = read_dataset(f, S.D_CRC, crcs)
    if a.shape != (n, 2) or a.dtype != np.uint32:
        raise ShardError(f"{f.filename}: {S.D_CRC} is {a.shape} {a.dtype}, expected ({n}, 2) uint32")
    return a


def read_unlabelled(f: h5py.File, crcs: dict[str, int] | None = None) -> np.ndarray:
    """(N,) int64 pixels of id 255 per image (schema >= 6); -1 (unknown) for older shards."""
    n = int(f.attrs["num_images"])
    if S.D_UNLABELLED not in f:
        if int(f.attrs["schema_version"]) >= 6:
            raise ShardError(f"{f.filename}: lacks {S.D_UNLABELLED}")
        return np.full(n, -1, np.int64)
    a = read_dataset(f, S.D_UNLABELLED, crcs)
    if a.shape != (n,) or a.dtype.kind not in "iu":
        raise ShardError(f"{f.filename}: {S.D_UNLABELLED} is {a.shape} {a.dtype}, expected ({n},) int64")
    return a.astype(np.int64, copy=False)


def read_ignore(f: h5py.File, crcs: dict[str, int] | None = None) -> dict[str, np.ndarray]:
    """A shard's ignore regions (flat boxes + per-image offsets); a shard older than schema 5 has none."""
    n = int(f.attrs["num_images"])
    if S.D_IGNORE_OFFSETS in f:
        return dict(ignore_offsets=read_dataset(f, S.D_IGNORE_OFFSETS, crcs),
                    ignore_boxes=read_dataset(f, S.D_IGNORE_BOXES, crcs))
    if int(f.attrs["schema_version"]) >= 5:
        raise ShardError(f"{f.filename}: lacks {S.D_IGNORE_OFFSETS}")
    return dict(ignore_offsets=np.zeros(n + 1, np.int64), ignore_boxes=np.zeros((0, 4), np.float32))


def read_persons(f: h5py.File, crcs: dict[str, int] | None = None) -> dict[str, np.ndarray]:
    """All person arrays of a shard; fields an older schema lacks filled with their documented defaults."""
    out: dict[str, np.ndarray] = {}
    n = int(read_dataset(f, S.D_PERSON_OFFSETS, crcs)[-1])
    for k in PERSON_FIELD_NAMES:
        name = f"{S.G_PERSONS}/{k}"
        if name in f:
            out[k] = read_dataset(f, name, crcs)
        elif k in S.LEGACY_PERSON_DEFAULTS and int(f.attrs["schema_version"]) < S.PERSON_FIELD_SINCE[k]:
            out[k] = np.full((n,) + tuple(PERSON_FIELD[k].shape), S.LEGACY_PERSON_DEFAULTS[k], S.PERSON_DTYPES[k])
        else:
            raise ShardError(f"{f.filename}: lacks {name}")
    return out


class ShardDataset:
    """Samples of all shards under ``paths``, indexed globally in shard order.

    ``dataset[i]`` is the record of one image (the fields of :mod:`pmmd.record`, docs/shard-format.md): a dict of
    numpy arrays and Python values, P persons (P may be 0), G ignore regions, in the stored resolution H x W:

    - ``image`` (``uint8[H, W, 3]``, RGB), or with ``decode_image=False`` ``image_jpeg`` (``bytes``, the stored JPEG);
    - ``K`` (``float64[3, 3]``: intrinsics of the stored image, pixel-corner convention), ``image_size``
      (``int32[2]``: H, W);
    - ``depth`` (``float32[H, W]``: body-surface z in metres, 0 = background) and ``instance`` (``uint8[H, W]``:
      0 background, k + 1 person k, 255 a body present but not written). ``maps=False`` leaves both out;
      ``maps="lazy"`` holds ``read_maps`` instead, a function returning ``(depth, instance)`` (the augmentation calls it
      only where it needs the stored maps);
    - ``unlabelled_pixels`` (``int``): the image's instance pixels of id 255 (-1 for shards older than schema 6);
    - ``ignore_boxes`` (``float32[G, 4]``): regions that are neither a person nor background, xyxy stored pixels,
      not clipped;
    - ``dataset``, ``split``, ``source`` (the image's path relative to the dataset root, or ``<video>#<frame>``),
      ``joints2d_format``, ``joints3d_format`` (``str``) and ``index`` (``int``, the global index);
    - per person, a leading P axis, camera frame (OpenCV: x right, y down, z forward), metres:
      ``global_orient`` (``float32[P, 3]``) and ``body_pose`` (``float32[P, 69]``), axis-angle; ``betas``
      (``float32[P, 11]``, the 11th the kid-template weight, 0 for adults); ``transl`` and ``pelvis``
      (``float32[P, 3]``, pelvis = J0(betas) + transl); ``is_kid`` (``bool[P]``); ``gender`` (``int8[P]``, index into
      :data:`pmmd.record.GENDERS`); ``person_id`` (``int32[P]``, index in the source annotation);
      ``joints2d`` (``float32[P, J, 3]``: x, y in stored pixels, confidence) and ``joints3d``
      (``float32[P, J3, 3]``), the dataset's own joints in the shard's formats;
      ``bbox_body``, ``bbox_body_flipped`` and ``bbox_visible`` (``float32[P, 4]``, xyxy stored pixels; NaN where
      unknown); ``box_source`` and ``pseudo_gt`` (``int8[P]``, indices into :data:`pmmd.record.BOX_SOURCES` /
      :data:`pmmd.record.PSEUDO_GT`); ``truncation``, ``occlusion``, ``occlusion_source`` (``float32[P]``, shares
      in [0, 1]); ``visible_pixels`` (``int32[P]``); ``is_valid``, ``has_smpl``, ``has_transl``, ``has_joints2d``,
      ``has_joints3d`` (``bool[P]``); ``reproj_error`` (``float32[P]``, pixels), ``reproj_error_box``
      (``float32[P]``, in units of the annotated box's long side) and ``joints3d_error`` (``float32[P]``, metres):
      the converter's self-checks, NaN where not checked.

    ``max_open`` bounds the open HDF5 handles per process (index data stays cached).

    Checks at construction (see :func:`shard_files`): a folder must be a merged output whose listed shards are all
    present (``allow_unmerged=True`` reads an unmerged part output), each shard opens and has the size and image
    count its manifest entry says; a shard older than schema 7 is hashed (once per process while the file is
    unchanged) and compared with its sha256 sidecar, else its manifest entry (one with neither is read unchecked).
    Checks on read (schema >= 7): each dataset of the index against its CRC-32 when first read, each JPEG and each
    image's maps against theirs at every read. A shard that cannot be read or fails a check raises
    :class:`ShardError` naming the file (docs/shard-format.md, "Checksums").
    """

    def __init__(
        self,
        paths: str | os.PathLike | Sequence[str | os.PathLike],
        *,
        decode_image: bool = True,
        maps: bool | str = True,
        max_open: int = 64,
        allow_unmerged: bool = False,
        recursive: bool = False,
    ) -> None:
        listing: dict[Path, dict[str, Any]] = {}
        self.paths = shard_files(paths, allow_unmerged=allow_unmerged, recursive=recursive, listing=listing)
        self.decode_image = decode_image
        self.maps = maps
        self.max_open = max(1, int(max_open))
        counts, legacy = [], []
        for p in self.paths:
            with open_shard(p) as f:
                counts.append(int(f.attrs["num_images"]))
                if int(f.attrs["schema_version"]) < S.CRC_SINCE:
                    legacy.append(p)
            e = listing.get(p)
            if e is not None and (e["bytes"] != p.stat().st_size or e["images"] != counts[-1]):
                raise ShardError(f"{p}: {p.stat().st_size} bytes, {counts[-1]} images; the manifest says "
                                 f"{e['bytes']} bytes, {e['images']} images (truncated or replaced?)")
        check_sha256(legacy, listing)
        self.counts = np.asarray(counts, np.int64)
        self.starts = np.concatenate([[0], np.cumsum(self.counts)]).astype(np.int64)
        self._reset()

    def _reset(self) -> None:
        self._pid = os.getpid()
        self._shards: dict[int, _Shard] = {}
        self._open: OrderedDict[int, None] = OrderedDict()

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        for k in ("_pid", "_shards", "_open"):
            state.pop(k)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._reset()

    def __len__(self) -> int:
        return int(self.starts[-1])

    def locate(self, index: int) -> tuple[int, int]:
        """Global index -> (shard number, image number inside the shard)."""
        i = int(index)
        if i < 0:
            i += len(self)
        if not 0 <= i < len(self):
            raise IndexError(f"index {index} out of range for {len(self)} samples")
        k = int(np.searchsorted(self.starts, i, side="right")) - 1
        return k, i - int(self.starts[k])

    def _shard(self, k: int) -> _Shard:
        if os.getpid() != self._pid:
            # Forked: handles inherited from the parent must not be used (or closed) here.
            self._reset()
        s = self._shards.get(k)
        if s is None:
            s = self._shards[k] = load_shard_index(open_shard(self.paths[k]))
        elif s.file is None:
            s.file = open_shard(self.paths[k])
        self._open[k] = None
        self._open.move_to_end(k)
        while len(self._open) > self.max_open:
            old, _ = self._open.popitem(last=False)
            self._shards[old].file.close()
            self._shards[old].file = None
            self._shards[old].blobs = None
        return s

    def shard_attrs(self, k: int) -> dict[str, Any]:
        """Attributes of shard ``k`` (dataset, split, joint formats, spec, unit, counts, ...)."""
        return self._shard(k).attrs

    def source(self, index: int) -> str:
        """The ``source`` of sample ``index`` (from the shard's index; nothing decoded)."""
        k, j = self.locate(index)
        return self._shard(k).source[j]

    def __getitem__(self, index: int) -> dict[str, Any]:
        k, j = self.locate(index)
        with self._reading(k, f"image {j} does not read"):
            return self._read(k, j)

    @contextlib.contextmanager
    def _reading(self, k: int, what: str) -> Iterator[None]:
        """A damaged shard's read error as one ShardError naming the file and ``what``."""
        try:
            yield
        except ShardError:
            raise
        except (OSError, ValueError, KeyError) as e:
            raise ShardError(f"{self.paths[k]}: {what}: {str(e).splitlines()[0][:200]}") from None

    def _read(self, k: int, j: int) -> dict[str, Any]:
        s = self._shard(k)
        a = s.attrs
        out: dict[str, Any] = {
            "index": int(self.starts[k]) + j,
            "K": s.K[j].copy(),
            "image_size": s.image_size[j].copy(),
            "dataset": a["dataset"],
            "split": a["split"],
            "source": s.source[j],
            "joints2d_format": a["joints2d_format"],
            "joints3d_format": a["joints3d_format"],
        }
        blob = s.jpeg(j)
        if self.decode_image:
            out["image"] = decode_jpeg(blob)
        else:
            out["image_jpeg"] = blob.tobytes()
        out["unlabelled_pixels"] = int(s.unlabelled[j])
        if self.maps == "lazy":  # decoded only if the augmentation needs them (pmmd.augment.core.finish)
            out["read_maps"] = functools.partial(self._maps, k, j)
        elif self.maps:
            out["depth"], out["instance"] = s.maps(j)
        g0, g1 = int(s.ignore_offsets[j]), int(s.ignore_offsets[j + 1])
        out["ignore_boxes"] = s.ignore_boxes[g0:g1].copy()
        p0, p1 = int(s.person_offsets[j]), int(s.person_offsets[j + 1])
        for name in PERSON_FIELD_NAMES:
            out[name] = s.persons[name][p0:p1].copy()
        return out

    def _maps(self, k: int, j: int) -> tuple[np.ndarray, np.ndarray]:
        with self._reading(k, f"image {j}'s maps do not read"):
            return self._shard(k).maps(j)

    def close(self) -> None:
        """Close this process's handles (the dataset stays usable; they reopen on demand)."""
        if os.getpid() == self._pid:
            for s in self._shards.values():
                if s.file is not None:
                    s.file.close()
        self._reset()
