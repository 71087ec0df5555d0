"""``pmmd-prepare lspet`` options: ``pmmd-prepare lsp``'s with HR-LSPET's layout."""

from __future__ import annotations

import argparse

from pmmd.converters.lsp import arguments as lsp
from pmmd.converters.lsp.reader import LSPET

HELP = "HR-LSPET (PNG images + joints.mat (14, 3, 10000), + EFT LSPet fits) -> shards"


def add_arguments(p: argparse.ArgumentParser) -> None:
    lsp.add_arguments(p, LSPET)
