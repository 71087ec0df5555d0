"""``pmmd-prepare lspet``: HR-LSPET (``im%05d.png`` + ``joints.mat`` (14, 3, 10000)) -> shards: ``pmmd-prepare lsp``
with HR-LSPET's layout (pmmd/converters/lsp). See datasets/lsp.md."""

from __future__ import annotations

import argparse

from pmmd.converters.lsp import command as lsp
from pmmd.converters.lsp.reader import LSPET


def run(args: argparse.Namespace) -> int:
    return lsp.run(args, LSPET)
