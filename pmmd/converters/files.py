"""The user's input files and folders: paths named in annotations made safe relative paths, input folders as
every path below them is named, and JSON files read with one-line errors."""

from __future__ import annotations

import json
import os
import zipfile
import zlib
from pathlib import Path
from typing import Any


def clean_relative(path: str | os.PathLike) -> str | None:
    """``path`` as a clean relative POSIX path (no '.', no '..', no empty parts), or None if it is absolute or
    climbs out of its base. Purely lexical: symlinks below the base (the user's own) are followed later as usual."""
    text = str(path).replace("\\", "/")
    if not text or text.startswith("/") or (len(text) > 1 and text[1] == ":"):
        return None
    parts: list[str] = []
    for part in text.split("/"):
        if part in ("", "."):
            continue
        if part == "..":
            if not parts:
                return None
            parts.pop()
        else:
            parts.append(part)
    return "/".join(parts) or None


def input_folder(path: str | os.PathLike) -> str:
    """An input folder option (``--root``, a fits folder) as every path below it is named: user expanded, absolute,
    symlinks resolved, as :func:`pmmd.shards.describe_sources` records it, so that the runner writes the paths that
    reject messages name below it relative to it (:func:`pmmd.shards.ledger.relative_message`)."""
    return str(Path(path).expanduser().resolve())


def relative_inside(path: str | os.PathLike, base: str | os.PathLike) -> str | None:
    """Clean relative path of ``path`` below ``base`` (lexically, both made absolute), or None if outside."""
    p, b = os.path.normpath(os.path.abspath(path)), os.path.normpath(os.path.abspath(base))
    rel = os.path.relpath(p, b)
    return None if rel == os.curdir else clean_relative(rel)


def read_json(path: str | os.PathLike, what: str, error: type[Exception]) -> Any:
    """The parsed JSON file ``path``; FileNotFoundError ('{what} not found: ...') if it is not a file, ``error``
    (one line) if it is not valid JSON."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{what} not found: {p}")
    try:
        return json.loads(p.read_bytes())
    except (ValueError, UnicodeDecodeError) as e:
        raise error(f"{p}: not valid JSON ({str(e)[:120]})") from None


def read_npz(path: str | os.PathLike, what: str, error: type[Exception]) -> dict[str, Any]:
    """Every array of the NPZ file ``path`` (read whole, never a pickle); FileNotFoundError ('{what} not found: ...')
    if it is not a file, ``error`` (one line naming the file) if it is not a readable NPZ: truncated (not a zip),
    a damaged member (CRC or deflate error), a member that is not an array or holds Python objects."""
    import numpy as np

    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{what} not found: {p}")
    try:
        with np.load(p, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error) as e:
        raise error(f"{p}: not a readable NPZ without pickles ({str(e)[:120]})") from None
