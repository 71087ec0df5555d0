"""pmmd-prepare DATASET ...: convert a dataset release into pmmd shards (converters in pmmd.converters).

--config FILE.yaml (e.g. pipelines/prepare_agora.yaml, also found inside an installed pmmd) sets option defaults
from the file's options mapping (option names with _ or -); options given on the command line win.
`pmmd-prepare DATASET --help` lists a dataset's options.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from pmmd import runtime
from pmmd.body.files import BodyModelError
from pmmd.cli import EXIT_FAILED, EXIT_USAGE, HelpFormatter, OneLineParser, fail, interruptible, plain
from pmmd.converters import CONVERTERS, converter_doc, load_arguments, load_converter


def read_config(path: str, converter: str, parser: argparse.ArgumentParser) -> dict[str, Any]:
    """The ``options`` of a pipeline YAML (a file, or a shipped config's name), checked against the converter's
    options."""
    from pmmd.configs import read_config as read_yaml

    try:
        cfg = read_yaml(path)
    except (FileNotFoundError, ValueError) as e:
        raise SystemExit(f"pmmd-prepare: {e}")
    if cfg.get("converter", converter) != converter:
        raise SystemExit(f"{path} is a config for {cfg['converter']!r}, not {converter!r}")
    opts = {str(k).replace("-", "_"): v for k, v in (cfg.get("options") or {}).items()}
    known = {a.dest for a in parser._actions}
    unknown = sorted(set(opts) - known)
    if unknown:
        raise SystemExit(f"{path}: unknown option(s) {unknown} for pmmd-prepare {converter}")
    return opts


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The parser. Given the command line ``argv``, only the options of the converter it names are built; without
    ``argv``, every converter's. Options come from the light ``arguments`` modules, so neither ``--help`` nor a
    usage error imports a converter."""
    chosen = None if argv is None else next((a for a in argv if not a.startswith("-")), "")
    ap = OneLineParser(prog="pmmd-prepare", description=plain(__doc__), formatter_class=HelpFormatter)
    sub = ap.add_subparsers(dest="dataset", required=True, metavar="DATASET")
    for name in CONVERTERS:
        mod = load_arguments(name)
        if chosen is not None and name != chosen:
            sub.add_parser(name, help=mod.HELP)
            continue
        p = sub.add_parser(name, help=mod.HELP, description=plain(converter_doc(name)),
                           formatter_class=HelpFormatter)
        p.add_argument("--config", help="YAML with option defaults (a file, or a shipped config such as "
                                        "pipelines/prepare_<dataset>.yaml)")
        mod.add_arguments(p)
        for a in p._actions:  # options the converter left without help still show their default
            if a.help is None and a.option_strings and a.default is not None and a.default is not False:
                a.help = "(default: %(default)s)"
    return ap


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    argv = sys.argv[1:] if argv is None else list(argv)
    ap = build_parser(argv)
    args = ap.parse_args(argv)
    if getattr(args, "config", None):
        sub = next(a for a in ap._actions if isinstance(a, argparse._SubParsersAction)).choices[args.dataset]
        sub.set_defaults(**read_config(args.config, args.dataset, sub))
        args = ap.parse_args(argv)
    return args


@interruptible("pmmd-prepare", "finished shards are kept: run the same command again to resume")
def main(argv: list[str] | None = None) -> int:
    runtime.pyopengl_egl()
    args = parse_args(argv)
    mod = load_converter(args.dataset)
    try:
        return int(mod.run(args) or 0)
    except (OSError, ValueError, BodyModelError, RuntimeError) as e:  # one line, no traceback
        from pmmd.shards.files import is_disk_full
        from pmmd.shards.outdir import WriteFailed
        from pmmd.shards.runner import UnitFailed

        # the run converted and then could not go on (a full disk, a unit that failed): resumable, exit 1;
        # anything else is the command line or an input it names: nothing was done, exit 2
        ran = isinstance(e, (WriteFailed, UnitFailed)) or is_disk_full(e)
        return fail(f"pmmd-prepare {args.dataset}", e, EXIT_FAILED if ran else EXIT_USAGE)


if __name__ == "__main__":
    sys.exit(main())
