"""The shard sets a command line names (``--data NAME=SHARDS_DIR``), checked before anything is built.

``NAME`` is the ``dataset`` the shards record (a merged folder's ``manifest.json``, a single shard file's attributes):
it selects the set's mixing probability, so a set under another dataset's name is refused. Imports no torch.
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping

from .config import ConfigError


def recorded_dataset(path: Path) -> str:
    """The dataset name the shards at ``path`` (a merged shard folder or one shard file) were converted as."""
    from pmmd.shards.manifest import read_manifest
    from pmmd.shards.reader import open_shard

    if path.is_dir():
        return str(read_manifest(path).get("dataset", ""))
    with open_shard(path) as f:
        return str(f.attrs.get("dataset", ""))


def parse_data_spec(text: str, mixing: Mapping[str, float] | None = None) -> tuple[str, Path]:
    """``NAME=SHARDS_DIR`` -> (name, folder); the folder must hold shards. With ``mixing`` (a training set's
    recipe table), ``NAME`` must have a probability there and be the dataset the shards record; a
    :class:`ConfigError` (one line) says what is wrong otherwise."""
    from pmmd.shards.reader import shard_files

    name, sep, folder = text.partition("=")
    if not sep or not name or not folder:
        raise ConfigError(f"--data/--val takes NAME=SHARDS_DIR, got {text!r}")
    if mixing is not None and name not in mixing:
        raise ConfigError(f"no mixing probability for data set '{name}' (known: {', '.join(sorted(mixing))}); "
                          f"NAME is the dataset the shards record, a new one also needs data.mixing.{name}=P")
    path = Path(folder)
    if not path.exists():
        raise ConfigError(f"data set '{name}': no shard folder at {path}")
    try:
        shard_files(path)  # raises, naming the folder, when it holds no shards
        recorded = name if mixing is None else recorded_dataset(path)
    except (OSError, ValueError) as e:  # ValueError: ShardError (e.g. an unmerged --part output)
        raise ConfigError(f"data set '{name}': {e}") from None
    if recorded != name:
        raise ConfigError(f"--data {name}=...: {path} holds {recorded!r} shards (the dataset its manifest records); "
                          f"give --data {recorded}={path}")
    return name, path
