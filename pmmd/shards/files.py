"""File plumbing of a shard folder: atomic publishing, checksum sidecars, and an HDF5 file object that survives a
full disk.

Every finished shard has a sidecar ``shard-NNNNN.h5.sha256`` (``sha256sum`` format) written by the writer before
the shard is published; it is the reference that resume, merge, the reader and ``pmmd-inspect --verify`` compare
the shard against (docs/shard-format.md, "Checksums").
"""

from __future__ import annotations

import errno
import hashlib
import os
import socket
from pathlib import Path

from pmmd.shards import schema as S


def temp_path_for(path: Path) -> Path:
    """Hidden temporary name beside ``path``; never matches ``shard-*.h5``."""
    return path.with_name(f".{path.stem}.{socket.gethostname()}-{os.getpid()}.h5.tmp")


def fsync_path(path: Path) -> None:
    """fsync a file or folder by path. A folder whose file system refuses fsync (EINVAL / ENOTSUP, e.g. some
    network or FUSE mounts, where renames and links are synchronous with the server anyway) is left as it is."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    except OSError as e:
        if not (e.errno in (errno.EINVAL, errno.ENOTSUP, errno.EBADF) and path.is_dir()):
            raise
    finally:
        os.close(fd)


def atomic_publish(tmp: Path, final: Path) -> None:
    """fsync ``tmp``, rename it to ``final`` and fsync the folder, so ``final`` is either absent or complete.
    ``tmp`` must be in ``final``'s folder: a rename within one folder is atomic on local and NFS file systems alike
    (pmmd never relies on a rename across folders)."""
    if tmp.parent != final.parent:
        raise ValueError(f"{tmp} is not beside {final}: pmmd publishes by a rename within one folder")
    fsync_path(tmp)
    os.replace(tmp, final)
    fsync_path(final.parent)


def link_new(tmp: Path, final: Path) -> bool:
    """Hard-link ``tmp`` to ``final`` if no ``final`` exists: True if linked, False if ``final`` is another file.

    OSError (other than EEXIST) where the file system has no hard links. On NFS a LINK whose reply was lost is
    retried by the client and then fails with EEXIST although it succeeded (open(2), "O_EXCL"), so an EEXIST is
    checked: ``final`` is ours iff it is ``tmp``'s inode (``tmp`` then has two links).
    """
    try:
        os.link(tmp, final)
    except FileExistsError:
        try:
            return os.stat(tmp).st_nlink == 2 and os.path.samefile(tmp, final)
        except FileNotFoundError:
            return False
    return True


def publish_new(tmp: Path, final: Path) -> None:
    """:func:`atomic_publish` that never replaces an existing ``final`` (FileExistsError instead).

    A hard link fails atomically if ``final`` exists (:func:`link_new`); on file systems without hard links it
    falls back to an existence check and a rename.
    """
    fsync_path(tmp)
    try:
        linked = link_new(tmp, final)
    except OSError:
        if final.exists():
            raise FileExistsError(errno.EEXIST, "a file of that name appeared while the shard was written", str(final))
        os.replace(tmp, final)
    else:
        if not linked:
            raise FileExistsError(errno.EEXIST, "a file of that name appeared while the shard was written", str(final))
        tmp.unlink()
    fsync_path(final.parent)


def write_text_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically; the temporary file is removed if anything fails (e.g. a full disk)."""
    tmp = path.with_name(f".{path.name}.{socket.gethostname()}-{os.getpid()}.tmp")
    try:
        tmp.write_text(text, encoding="utf-8")
        atomic_publish(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def sha256_file(path: str | os.PathLike, bufsize: int = 1 << 22) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(bufsize):
            h.update(chunk)
    return h.hexdigest()


def checksum_path(shard: Path) -> Path:
    """``shard-00007.h5`` -> ``shard-00007.h5.sha256``."""
    return shard.with_name(shard.name + S.CHECKSUM_SUFFIX)


def write_checksum(shard: Path, digest: str) -> None:
    """Publish the sidecar of ``shard`` (``sha256sum -c`` reads it)."""
    write_text_atomic(checksum_path(shard), f"{digest}  {shard.name}\n")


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


def is_disk_full(e: BaseException) -> bool:
    return isinstance(e, OSError) and e.errno in (errno.ENOSPC, errno.EDQUOT)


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
