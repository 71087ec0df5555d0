"""File plumbing of a shard folder: shard temporary names, checksum sidecars, and an HDF5 file object that survives
a full disk. Atomic publishing, fsync and sha256 are :mod:`pmmd.io`'s (re-exported here).

Every finished shard has a sidecar ``shard-NNNNN.h5.sha256`` (``sha256sum`` format) written by the writer before
the shard is published; it is the reference that resume, merge, the reader and ``pmmd-inspect --verify`` compare
the shard against (docs/shard-format.md, "Checksums").
"""

from __future__ import annotations

import os
import socket
from pathlib import Path

from pmmd.io import (  # noqa: F401  (the generic file plumbing, imported from here by shard code and tests)
    atomic_publish,
    fsync_path,
    is_disk_full,
    link_new,
    publish_new,
    sha256_file,
    write_text,
)
from pmmd.shards import schema as S

write_text_atomic = write_text


def temp_path_for(path: Path) -> Path:
    """Hidden temporary name beside ``path``; never matches ``shard-*.h5``."""
    return path.with_name(f".{path.stem}.{socket.gethostname()}-{os.getpid()}.h5.tmp")


def shard_temps(folder: Path, index: int | None = None) -> list[Path]:
    """Temporary files of shard writers (:func:`temp_path_for`) in ``folder``: all, or those of unit ``index``."""
    return sorted(folder.glob(".shard-*.h5.tmp" if index is None else f".shard-{index:05d}.*.h5.tmp"))


def checksum_path(shard: Path) -> Path:
    """``shard-00007.h5`` -> ``shard-00007.h5.sha256``."""
    return shard.with_name(shard.name + S.CHECKSUM_SUFFIX)


def write_checksum(shard: Path, digest: str) -> None:
    """Publish the sidecar of ``shard`` (``sha256sum -c`` reads it)."""
    write_text(checksum_path(shard), f"{digest}  {shard.name}\n")


def read_checksum(shard: Path) -> str | None:
    """The sha256 recorded for ``shard`` at write time, None if it has no sidecar; ValueError if malformed."""
    p = checksum_path(shard)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        return None
    parts = text.split()
    if len(parts) != 2 or parts[1] != shard.name or len(parts[0]) != 64:
        raise ValueError(f"{p}: not a checksum file of {shard.name}")
    return parts[0].lower()


class GuardedFile:
    """A binary file for h5py's file-object driver that never reports a failed write to HDF5.

    After HDF5 sees a failed write (e.g. ENOSPC) its close crashes the process (measured: segfault with h5py 3 /
    HDF5 1.14). Here the first failure is kept in :attr:`error`; that and every later write go to an in-memory
    overlay that reads see, so HDF5 stays consistent and closes normally; the writer then raises the error.
    """

    def __init__(self, path: Path) -> None:
        self._f = open(path, "w+b", buffering=0)
        self._pos = 0
        self._late: list[tuple[int, bytes]] = []
        self.error: OSError | None = None

    def seek(self, offset: int, whence: int = 0) -> int:
        base = {0: 0, 1: self._pos, 2: self._size()}[whence]
        self._pos = base + offset
        return self._pos

    def tell(self) -> int:
        return self._pos

    def _size(self) -> int:
        return max([os.fstat(self._f.fileno()).st_size] + [o + len(b) for o, b in self._late])

    def write(self, data) -> int:
        b = bytes(data)
        if self.error is None:
            try:
                self._f.seek(self._pos)
                view = memoryview(b)
                while view:
                    view = view[self._write_at_pos(view):]
            except OSError as e:
                self.error = e
        if self.error is not None:
            self._late.append((self._pos, b))
        self._pos += len(b)
        return len(b)

    def _write_at_pos(self, view: memoryview) -> int:
        """One write(2) of the real file (may be short; raises OSError, e.g. ENOSPC)."""
        return self._f.write(view)

    def readinto(self, buf) -> int:
        mv = memoryview(buf).cast("B")
        n = len(mv)
        self._f.seek(self._pos)
        got = self._f.readinto(mv) or 0
        mv[got:] = bytes(n - got)
        for o, b in self._late:  # later writes win
            lo, hi = max(o, self._pos), min(o + len(b), self._pos + n)
            if lo < hi:
                mv[lo - self._pos : hi - self._pos] = b[lo - o : hi - o]
        self._pos += n
        return n

    def read(self, n: int = -1) -> bytes:
        if n < 0:
            n = max(0, self._size() - self._pos)
        buf = bytearray(n)
        self.readinto(buf)
        return bytes(buf)

    def truncate(self, size: int | None = None) -> int:
        size = self._pos if size is None else size
        if self.error is None:
            try:
                self._f.truncate(size)
            except OSError as e:
                self.error = e
        return size

    def flush(self) -> None:
        pass  # unbuffered

    def close(self) -> None:
        self._f.close()
