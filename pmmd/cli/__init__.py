"""Command-line entry points; shared help formatting (plain text, defaults shown).

Entry-point modules import torch, open3d, OpenCV, h5py and the model only once a command's arguments are
checked, so ``--help`` and a usage or recipe error answer at once (tests/cli/test_cli.py checks the import set of
every command's ``--help`` and of typical usage errors). ``pmmd-prepare DATASET`` loads that one converter, which
imports OpenCV and h5py.

Exit status, the same for every pmmd command (docs/reliability.md):
    0    done;
    1    the job ran and failed or found problems: ``--verify`` / merge problems, some images could not be
         predicted, a non-finite loss stopped training, the disk filled up while writing (resumable);
    2    nothing was done: the command line, a recipe / config, or an input it names is wrong (one line says
         which), e.g. an unknown option, a missing folder, a broken annotation file, a wrong SMPL file;
    130  interrupted (Ctrl-C).
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import re
import sys
import warnings
from typing import Iterator, NoReturn


class OneLineParser(argparse.ArgumentParser):
    """ArgumentParser whose usage errors are one line (``prog: error: ... (see prog --help)``), exit status 2,
    instead of the whole usage block; subcommand parsers inherit it."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def positive_int(text: str) -> int:
    """argparse ``type`` for counts that must be >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 1, 2, 130


def interruptible(prog: str, hint: str = ""):
    """Decorator for a command's ``main``: Ctrl-C is one line on stderr and exit 130, not a traceback (what was
    finished stays; converters resume with the same command)."""
    def wrap(main):
        @functools.wraps(main)
        def run(*args, **kwargs):
            try:
                return main(*args, **kwargs)
            except KeyboardInterrupt:
                print(f"{prog}: interrupted" + (f"; {hint}" if hint else ""), file=sys.stderr)
                return EXIT_INTERRUPTED
        return run
    return wrap


def fail(prog: str, error: BaseException | str, status: int = EXIT_USAGE) -> int:
    """Print a user error as one line on stderr; returns the exit status (2, nothing done, unless given)."""
    text = " ".join(str(error).split("\n")).strip() or type(error).__name__
    print(f"{prog}: {text}", file=sys.stderr)
    return status


@contextlib.contextmanager
def warnings_as_lines(prog: str, category: type[Warning]) -> Iterator[None]:
    """Inside the block every warning of ``category`` is one line on stderr, ``prog: warning: MESSAGE`` (Python's
    own format adds the source file and line); other warnings show as they would."""
    with warnings.catch_warnings():
        shown = warnings.showwarning

        def show(message, cat, filename, lineno, file=None, line=None):
            if issubclass(cat, category):
                print(f"{prog}: warning: {' '.join(str(message).split())}", file=sys.stderr)
            else:
                shown(message, cat, filename, lineno, file, line)

        warnings.showwarning = show
        warnings.simplefilter("always", category)
        yield


_ROLE = re.compile(r":(?:class|func|meth|mod|attr|data|obj|exc):`~?([^`]+)`")


def plain(text: str | None) -> str:
    """Docstring text without reST markup: ``x`` -> x, :class:`pmmd.X` -> pmmd.X, *x* -> x."""
    if not text:
        return ""
    text = _ROLE.sub(r"\1", text)
    text = re.sub(r"``([^`]+)``", r"\1", text)
    text = re.sub(r"(?<![\w*])\*([^*\s][^*]*)\*(?![\w*])", r"\1", text)
    return text.strip()


class HelpFormatter(argparse.RawDescriptionHelpFormatter, argparse.ArgumentDefaultsHelpFormatter):
    """Descriptions keep their line breaks; every option with a default shows it."""

    def _get_help_string(self, action: argparse.Action) -> str:
        h = action.help or ""
        d = action.default
        if "default" in h or d is None or d is False or d is argparse.SUPPRESS or not action.option_strings or (
                isinstance(d, (list, tuple)) and not d):
            return h
        return h + " (default: %(default)s)"
