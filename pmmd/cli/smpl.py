"""pmmd-smpl: check, convert and generate SMPL-format body model files."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from pmmd.body.files import (BodyModelError, convert_to_npz, find_kid_template, find_model_file, read_kid_template,
                             resolve_smpl_dir)
from pmmd.cli import HelpFormatter, OneLineParser, fail, interruptible, plain
from pmmd.io import write_bytes
from pmmd.record import GENDERS


def _convert(args: argparse.Namespace) -> int:
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise BodyModelError(f"--out {out} is a file, not a folder")
    found = []
    for gender in GENDERS:
        try:
            found.append((gender, find_model_file(args.smpl_dir, gender)))
        except BodyModelError as e:
            print(f"skip {gender}: {e}", file=sys.stderr)
    if not found:
        raise BodyModelError(f"no SMPL model file to convert in {args.smpl_dir or '$PMMD_SMPL_DIR'}")
    out.mkdir(parents=True, exist_ok=True)
    for gender, src in found:
        dst = convert_to_npz(src, out / f"SMPL_{gender.upper()}.npz")
        print(f"{src} -> {dst}")
    kid = find_kid_template(args.smpl_dir)
    if kid is not None:
        read_kid_template(kid)  # refuse a broken or hostile template instead of copying it
        write_bytes(out / kid.name, kid.read_bytes())
        print(f"{kid} -> {out / kid.name}")
    return 0


def _check(args: argparse.Namespace) -> int:
    from pmmd.body import load_body_model  # torch + smplx: only when a command runs

    status = 0
    for gender in GENDERS:
        try:
            bm = load_body_model(args.smpl_dir, gender)
        except BodyModelError as e:
            print(f"{gender}: {e}")
            status = 1
            continue
        ident = bm.identity
        tag = " [pmmd stand-in, NOT SMPL]" if ident["standin"] else ""
        print(f"{gender}: {ident['file']} sha256={ident['sha256'][:16]}…{tag}")
    print(f"kid template: {find_kid_template(args.smpl_dir) or 'not found (needed for AGORA kids)'}")
    return status


@interruptible("pmmd-smpl")
def main(argv: list[str] | None = None) -> int:
    ap = OneLineParser(prog="pmmd-smpl", description=plain(__doc__), formatter_class=HelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("convert", help="write clean .npz files (no chumpy) from the SMPL .pkl files of a folder",
                       formatter_class=HelpFormatter)
    c.add_argument("--smpl-dir", help="folder with the SMPL files (default: $PMMD_SMPL_DIR)")
    c.add_argument("--out", required=True, help="output folder for SMPL_{NEUTRAL,MALE,FEMALE}.npz")
    k = sub.add_parser("check", help="find and load the neutral, male and female models", formatter_class=HelpFormatter)
    k.add_argument("--smpl-dir", help="folder with the SMPL files (default: $PMMD_SMPL_DIR)")
    s = sub.add_parser("standin", help="write pmmd's stand-in body model (NOT SMPL) in SMPL's file format",
                       formatter_class=HelpFormatter)
    s.add_argument("--out", required=True, help="output folder")
    args = ap.parse_args(argv)
    try:
        if args.cmd in ("convert", "check"):
            resolve_smpl_dir(args.smpl_dir)  # a missing folder: one line, not one per gender
        if args.cmd == "convert":
            return _convert(args)
        if args.cmd == "check":
            return _check(args)
        from pmmd.body.standin import write_standin

        if Path(args.out).exists() and not Path(args.out).is_dir():
            raise OSError(f"--out {args.out} is a file, not a folder")
        print(f"wrote the pmmd stand-in body model (NOT SMPL) to {write_standin(args.out)}")
    except (BodyModelError, OSError) as e:  # a missing --smpl-dir folder, a wrong or unreadable model, a file
        return fail(f"pmmd-smpl {args.cmd}", e)
    return 0


if __name__ == "__main__":
    sys.exit(main())
