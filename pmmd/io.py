"""Writing files: every file pmmd writes appears whole or not at all.

A file is written under a hidden temporary name beside it (:func:`temp_path`), fsync'd, published by one rename or
hard link within its folder, and the folder is fsync'd; the temporary file is removed if anything fails (an
exception of the writer, a full disk, Ctrl-C). A rename within one folder is atomic on local and NFS file systems
alike; pmmd never relies on a rename across folders. Two ways to publish:

- replace (``replace=True``, :func:`atomic_publish`): ``os.replace`` over an existing file, so readers see the old
  file or the new one, never none;
- never replace (``replace=False``, :func:`publish_new`): FileExistsError if the target exists (a hard link, which
  fails atomically, else an existence check and a rename).

Writers: :func:`write_bytes`, :func:`write_text`, :func:`write_json`, :func:`torch_save`, :func:`atomic_open` (a
file object), :func:`atomic_path` (a temporary path for a library that opens the file itself), :func:`atomic_folder`
(a whole folder) and :func:`publish_link` (another name of an existing file); :func:`move_aside` takes a file
away under a temporary name (a stale lock's takeover). Checksums: :func:`sha256_file`, :func:`sha256_cached`.

Only the standard library is imported here (torch inside :func:`torch_save`), so command-line tools that write
files still start fast.
"""

from __future__ import annotations

import errno
import hashlib
import json
import os
import re
import secrets
import shutil
import socket
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any, Iterator

TEMP_SUFFIX = ".tmp"


# ------------------------------------------------------------------------------------------------ names
def temp_path(path: str | os.PathLike) -> Path:
    """``.<name>.<host>-<pid>.<random>.tmp`` beside ``path``: hidden, in the same folder (so publishing is a rename
    within one folder), unique per call, and naming the host and process that wrote it (:func:`temp_pid`)."""
    path = Path(path)
    return path.with_name(f".{path.name}.{socket.gethostname()}-{os.getpid()}.{secrets.token_hex(4)}{TEMP_SUFFIX}")


def temp_pid(name: str, target: str) -> int | None:
    """The pid of the process of *this host* that made the temporary file ``name`` (a :func:`temp_path` name) for
    the file ``target``; None if ``name`` is no such file (another target, another host, not a temporary name)."""
    host = re.escape(socket.gethostname())
    m = re.fullmatch(rf"\.{re.escape(target)}\.{host}-(\d+)\.[0-9a-f]{{8}}{re.escape(TEMP_SUFFIX)}", name)
    return int(m.group(1)) if m else None


# ----------------------------------------------------------------------------------------------- fsync
def fsync_path(path: str | os.PathLike) -> None:
    """fsync a file or folder by path. A folder whose file system refuses fsync (EINVAL / ENOTSUP, e.g. some
    network or FUSE mounts, where renames and links are synchronous with the server anyway) is left as it is."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    except OSError as e:
        if not (e.errno in (errno.EINVAL, errno.ENOTSUP, errno.EBADF) and os.path.isdir(path)):
            raise
    finally:
        os.close(fd)


def is_disk_full(e: BaseException) -> bool:
    return isinstance(e, OSError) and e.errno in (errno.ENOSPC, errno.EDQUOT)


# --------------------------------------------------------------------------------------------- publish
def atomic_publish(tmp: Path, final: Path) -> None:
    """fsync ``tmp``, rename it to ``final`` (replacing an existing file atomically) and fsync the folder, so
    ``final`` is always a complete file. ``tmp`` must be in ``final``'s folder."""
    if Path(tmp).parent != Path(final).parent:
        raise ValueError(f"{tmp} is not beside {final}: pmmd publishes by a rename within one folder")
    fsync_path(tmp)
    os.replace(tmp, final)
    fsync_path(Path(final).parent)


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
    """:func:`atomic_publish` that never replaces an existing ``final`` (FileExistsError instead); ``tmp`` is gone
    afterwards.

    A hard link fails atomically if ``final`` exists (:func:`link_new`); on file systems without hard links it
    falls back to an existence check and a rename.
    """
    fsync_path(tmp)
    try:
        linked = link_new(tmp, final)
    except OSError:
        if os.path.lexists(final):
            raise FileExistsError(errno.EEXIST, "a file of that name appeared while it was written",
                                  str(final)) from None
        os.replace(tmp, final)
    else:
        if not linked:
            raise FileExistsError(errno.EEXIST, "a file of that name appeared while it was written", str(final))
        os.unlink(tmp)
    fsync_path(Path(final).parent)


def move_aside(path: str | os.PathLike) -> Path | None:
    """Rename ``path`` to a :func:`temp_path` beside it (one atomic rename within its folder, so of two processes
    doing this at once one gets the file): the new path, or None where ``path`` does not exist."""
    aside = temp_path(path)
    try:
        os.rename(path, aside)
    except FileNotFoundError:
        return None
    return aside


def _publish(tmp: Path, final: Path, replace: bool) -> None:
    (atomic_publish if replace else publish_new)(tmp, final)


# --------------------------------------------------------------------------------------------- writers
@contextmanager
def atomic_path(path: str | os.PathLike, *, replace: bool = True) -> Iterator[Path]:
    """``with atomic_path(p) as tmp:`` write the file ``tmp`` (e.g. with a library that opens it by name); when the
    block ends without an exception ``tmp`` is published as ``p``, else it is removed and ``p`` is left as it was.
    ``replace=False``: FileExistsError where ``p`` exists (:func:`publish_new`)."""
    final = Path(path)
    tmp = temp_path(final)
    try:
        yield tmp
        _publish(tmp, final, replace)
    finally:
        tmp.unlink(missing_ok=True)


@contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "w", *, replace: bool = True, encoding: str | None = None,
                newline: str | None = None) -> Iterator[IO[Any]]:
    """``with atomic_open(p, "wb") as f:`` -- :func:`atomic_path` for a file object (``"w"`` or ``"wb"``; text is
    UTF-8 unless ``encoding`` says otherwise)."""
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_open writes a new file: mode 'w' or 'wb', not {mode!r}")
    if mode == "w" and encoding is None:
        encoding = "utf-8"
    with atomic_path(path, replace=replace) as tmp, open(tmp, mode, encoding=encoding, newline=newline) as f:
        yield f


def write_bytes(path: str | os.PathLike, data: bytes, *, replace: bool = True) -> Path:
    """Write ``data`` to ``path`` atomically; returns ``path``."""
    with atomic_open(path, "wb", replace=replace) as f:
        f.write(data)
    return Path(path)


def write_text(path: str | os.PathLike, text: str, *, replace: bool = True, encoding: str = "utf-8") -> Path:
    """Write ``text`` to ``path`` atomically; returns ``path``."""
    with atomic_open(path, "w", replace=replace, encoding=encoding) as f:
        f.write(text)
    return Path(path)


def write_json(path: str | os.PathLike, obj: Any, *, end: str = "\n", replace: bool = True, **dumps: Any) -> Path:
    """Write ``json.dumps(obj, **dumps) + end`` to ``path`` atomically (nothing is written if ``obj`` cannot be
    serialised); returns ``path``."""
    return write_text(path, json.dumps(obj, **dumps) + end, replace=replace)


def torch_save(obj: Any, path: str | os.PathLike, *, replace: bool = True) -> Path:
    """``torch.save(obj)`` to ``path`` atomically; returns ``path``. A failed write (a full disk) is the OSError of
    the file, not the RuntimeError torch makes of it."""
    import torch

    try:
        with atomic_open(path, "wb", replace=replace) as f:
            torch.save(obj, f)
    except RuntimeError as e:  # torch's zip writer reports an exception of the file object's write() this way
        cause = os_error(e)
        if cause is None:
            raise
        raise cause from None
    return Path(path)


def os_error(e: BaseException) -> OSError | None:
    """The OSError that caused ``e`` (``e`` itself, or in its chain of causes and contexts), if any."""
    seen = set()
    while e is not None and id(e) not in seen:
        if isinstance(e, OSError):
            return e
        seen.add(id(e))
        e = e.__cause__ or e.__context__
    return None


def publish_link(src: str | os.PathLike, final: str | os.PathLike) -> Path:
    """Make ``final`` another name of the existing file ``src`` -- a hard link, a copy where the file system has
    none -- replacing an existing ``final`` atomically (``final`` is never missing meanwhile); returns ``final``."""
    with atomic_path(final) as tmp:
        try:
            os.link(src, tmp)
        except FileExistsError:  # an NFS LINK retried after a lost reply: it linked
            if not os.path.samefile(src, tmp):
                raise
        except OSError:
            shutil.copyfile(src, tmp)
    return Path(final)


def _fsync_tree(folder: Path) -> None:
    for root, _dirs, files in os.walk(folder, topdown=False):
        for name in files:
            fsync_path(os.path.join(root, name))
        fsync_path(root)


@contextmanager
def atomic_folder(path: str | os.PathLike) -> Iterator[Path]:
    """``with atomic_folder(d) as tmp:`` fill the new folder ``tmp``; when the block ends without an exception every
    file in it is fsync'd and ``tmp`` is renamed to ``d``, else ``tmp`` is removed. A folder is never replaced:
    FileExistsError (and ``tmp`` removed) where ``d`` exists, e.g. because another process published it first."""
    final = Path(path)
    tmp = temp_path(final)
    tmp.mkdir()
    try:
        yield tmp
        _fsync_tree(tmp)
        if os.path.lexists(final):
            raise FileExistsError(errno.EEXIST, "a folder of that name exists", str(final))
        try:
            os.rename(tmp, final)
        except OSError as e:  # a non-empty folder of that name appeared since the check
            if e.errno in (errno.EEXIST, errno.ENOTEMPTY):
                raise FileExistsError(errno.EEXIST, "a folder of that name appeared while it was written",
                                      str(final)) from None
            raise
        fsync_path(final.parent)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


# ------------------------------------------------------------------------------------------- checksums
def sha256_file(path: str | os.PathLike, bufsize: int = 1 << 22) -> str:
    """Hex sha256 of the file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(bufsize):
            h.update(chunk)
    return h.hexdigest()


_SHA256: dict[tuple, str] = {}  # (path, dev, ino, size, mtime_ns, ctime_ns) -> sha256, per process


def sha256_cached(path: str | os.PathLike) -> str:
    """:func:`sha256_file`, computed once per process for an unchanged file (same path, device, inode, size,
    mtime and ctime)."""
    st = os.stat(path)
    key = (str(Path(path).resolve()), st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns)
    if key not in _SHA256:
        _SHA256[key] = sha256_file(path)
    return _SHA256[key]
