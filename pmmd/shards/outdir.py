"""The output folder of a conversion: who may write it (lock), what it may hold (shard names), which inputs it was
made from (``sources.json``), and whether its finished shards still match their recorded checksums."""

from __future__ import annotations

import json
import os
import re
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

from pmmd.io import sha256_cached, sha256_file, write_json
from pmmd.locks import LockFile, describe_owner, read_lock
from pmmd.shards import schema as S
from pmmd.shards.files import read_checksum
from pmmd.threads import available_cores


class OutputFolderError(ValueError):
    """The output folder cannot be used as asked: files pmmd did not write, other inputs, another running
    converter, a full disk. The message is one line naming the file or folder."""


class WriteFailed(OutputFolderError):
    """Writing stopped part-way (a full disk, an I/O error, a file of a shard's name appearing): finished shards are
    kept and the same command resumes. The command line was fine, so pmmd-prepare exits 1, not 2."""


def shard_name(index: int) -> str:
    return f"shard-{index:05d}.h5"


def shard_index(name: str) -> int | None:
    """``shard-00042.h5`` -> 42; None for any name :func:`shard_name` does not produce."""
    m = re.fullmatch(S.SHARD_NAME_RE, name)
    if m is None or shard_name(int(m.group(1))) != name:
        return None
    return int(m.group(1))


def check_shard_names(out: Path, num_units: int | None) -> None:
    """Refuse shard-like files that no unit of this conversion writes (``shard-foo.h5``, an index beyond the units)."""
    bad = []
    for p in sorted(out.glob(S.SHARD_GLOB)):
        i = shard_index(p.name)
        if i is None:
            bad.append(f"{p.name} (not a name pmmd writes)")
        elif num_units is not None and i >= num_units:
            bad.append(f"{p.name} (beyond the {num_units} units of this conversion)")
    if bad:
        raise OutputFolderError(f"{out}: shard files that are not this conversion's: {', '.join(bad[:5])}"
                                f"{' ...' if len(bad) > 5 else ''}; move them away or use a fresh output folder")


# ------------------------------------------------------------------------------------------------ sources
def describe_sources(root: str | os.PathLike | None = None, *, folders: Mapping[str, Iterable] | None = None,
                     files: Iterable[str | os.PathLike] = (), **extra: Any) -> dict[str, Any]:
    """What a conversion reads, for ``run_conversion(sources=...)``: the resolved ``root``, named lists of resolved
    folders (e.g. fits, images), the sha256 of each annotation file (the dataset version; names relative to
    ``root`` where inside it) and any other JSON values."""
    base = Path(root).expanduser().resolve() if root is not None else None

    def name(p: Path) -> str:
        r = p.expanduser().resolve()
        if base is not None and r.is_relative_to(base):
            return r.relative_to(base).as_posix()
        return str(r)

    out: dict[str, Any] = {"root": str(base) if base is not None else None}
    out["folders"] = {k: [str(Path(v).expanduser().resolve()) for v in vs] for k, vs in sorted((folders or {}).items())}
    out["files_sha256"] = {name(Path(f)): sha256_file(f) for f in files}
    out.update(extra)
    json.dumps(out, allow_nan=False)
    return out


def check_sources(out: Path, sources: dict[str, Any] | None) -> None:
    """Refuse a run whose inputs differ from those recorded in ``sources.json`` by an earlier run into ``out``."""
    p = out / S.SOURCES
    if sources is None or not p.exists():
        return
    old = json.loads(p.read_text(encoding="utf-8"))
    new = json.loads(json.dumps(sources))
    if old != new:
        diff = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
        detail = "; ".join(f"{k}: {_short(old.get(k))} before, {_short(new.get(k))} now" for k in diff[:2])
        raise OutputFolderError(f"{out} was converted from other inputs (differs in {diff}: {detail}); use a fresh "
                                f"output folder")


def _short(v: Any, limit: int = 80) -> str:
    t = json.dumps(v, sort_keys=True)
    return t if len(t) <= limit else t[: limit - 3] + "..."


def record_sources(out: Path, sources: dict[str, Any] | None) -> None:
    """Publish ``sources.json`` unless it exists; never replaced, so of two parts starting at once with other inputs
    one is refused (:func:`check_sources` after the no-replace link)."""
    p = out / S.SOURCES
    if sources is None:
        return
    try:
        if json.loads(p.read_text(encoding="utf-8")) == json.loads(json.dumps(sources)):
            return  # already recorded (the usual resume or later part): no write, no fsync
    except (OSError, ValueError):
        pass
    try:
        write_json(p, sources, replace=False, indent=2, sort_keys=True)
    except FileExistsError:
        check_sources(out, sources)


# --------------------------------------------------------------------------------------------------- lock
class OutputLock(LockFile):
    """``with OutputLock(out, part, num_units):`` -- at most one converter per unit of an output folder.

    The lock file (``.pmmd-lock.all`` or ``.pmmd-lock.part-i-of-N``) is a :class:`pmmd.locks.LockFile`: the owner's
    machine (host, boot, pid namespace), pid, start time and Slurm job, and its part. Parts of one conversion whose
    units are disjoint run side by side; a run whose units overlap a live owner's is refused; a lock whose owner is
    known to be gone (:func:`pmmd.locks.owner_gone`) is taken over with a message.
    """

    def __init__(self, out: Path, part: tuple[int, int] | None, num_units: int) -> None:
        self.out, self.part, self.n = out, part, num_units
        super().__init__(out / (f"{S.LOCK_PREFIX}.all" if part is None else
                                f"{S.LOCK_PREFIX}.part-{part[0]}-of-{part[1]}"),
                         part=list(part) if part else None, num_units=num_units)

    def _overlaps(self, other: dict[str, Any]) -> bool:
        a, b = self.part, other.get("part")
        if a is None or b is None:
            return True
        return any(k % a[1] == a[0] and k % b[1] == b[0] for k in range(self.n))

    def _live_conflicts(self) -> list[tuple[Path, dict[str, Any]]]:
        found = []
        for p in sorted(self.out.glob(f"{S.LOCK_PREFIX}.*")):
            info = read_lock(p)
            if info is None or info == self.info or not self._overlaps(info):
                continue
            gone = self.gone(info)
            if gone and self.take_over(p, info, gone, str(self.out)):
                continue
            if gone:  # another run took it over first: judge the lock it holds now
                info = read_lock(p)
                if info is None or not self._overlaps(info):
                    continue
            found.append((p, info))
        return found

    def _refuse(self, conflicts: list[tuple[Path, dict[str, Any]]]) -> OutputFolderError:
        p, info = conflicts[0]
        return OutputFolderError(f"{self.out} is being written by another converter ({describe_owner(info)}, lock "
                                 f"file {p.name}); wait for it to finish, or delete {p} if that run is dead")

    def __enter__(self) -> "OutputLock":
        conflicts = self._live_conflicts()
        if conflicts:
            raise self._refuse(conflicts)
        try:
            created = self.create()
        except OSError as e:  # e.g. a full disk: no lock (and no temporary file) is left behind
            raise OutputFolderError(f"cannot write the lock file {self.path}: {e.strerror or e}") from None
        if not created:
            raise self._refuse(self._live_conflicts() or [(self.path, {})])
        conflicts = self._live_conflicts()  # another converter created an overlapping lock at the same moment
        if conflicts:
            self.path.unlink(missing_ok=True)
            raise self._refuse(conflicts)
        return self

    def __exit__(self, *exc: Any) -> None:
        self.release()


# -------------------------------------------------------------------------------------------- checksums
def verify_checksums(paths: Sequence[Path], recorded: Mapping[str, str] | None = None) -> dict[Path, str]:
    """Check every shard against its recorded sha256 (its sidecar, else ``recorded[name]``, e.g. the manifest's);
    hashes in parallel threads. Returns path -> sha256; raises :class:`OutputFolderError` naming the bad files."""
    recorded = recorded or {}

    def one(p: Path) -> tuple[Path, str, str | None]:
        try:
            want = read_checksum(p)
        except ValueError as e:
            return p, "", str(e)
        want = want or recorded.get(p.name)
        if want is None:
            return p, "", f"{p.name} has no checksum file {p.name}{S.CHECKSUM_SUFFIX} (not written by this pmmd)"
        got = sha256_cached(p)
        if got != want:
            return p, got, f"{p.name}: sha256 differs from the checksum recorded when it was written (corrupted or " \
                           f"modified)"
        return p, got, None

    with ThreadPoolExecutor(max(1, min(8, available_cores()))) as pool:
        res = list(pool.map(one, paths))
    bad = [msg for _, _, msg in res if msg]
    if bad:
        raise OutputFolderError(f"{paths[0].parent}: {'; '.join(bad[:3])}{' ...' if len(bad) > 3 else ''}; delete "
                                f"such a shard and its {S.CHECKSUM_SUFFIX} file to convert that unit again")
    return {p: d for p, d, _ in res}
