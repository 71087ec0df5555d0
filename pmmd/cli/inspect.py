"""pmmd-inspect PATH...: summary and distributions of shard folders; --verify; --plot out.png."""

from __future__ import annotations

from pathlib import Path
import sys

from rich.console import Console
from rich.table import Table

from pmmd.cli import interruptible
from pmmd.io import write_json


def _bins_table(title: str, counts: dict[str, int], unit: str = "persons") -> Table:
    t = Table(title=title, title_justify="left")
    t.add_column("bin")
    t.add_column(unit, justify="right")
    t.add_column("%", justify="right")
    total = sum(counts.values()) or 1
    for k, v in counts.items():
        t.add_row(k, f"{v:,}", f"{100 * v / total:.1f}")
    return t


def _fmt(q: dict, spec: str = ".1f") -> str:
    return "  ".join(f"{k} {v:{spec}}" if v is not None else f"{k} -" for k, v in q.items())


def render(stats: dict, console: Console) -> None:
    t = Table(title="Shards", title_justify="left")
    for c in ("dataset", "split", "shards", "images", "persons", "rejected images", "rejected persons"):
        t.add_column(c, justify="left" if c in ("dataset", "split") else "right")
    for g in stats["groups"]:
        t.add_row(g["dataset"], g["split"], f"{g['shards']:,}", f"{g['images_written']:,}", f"{g['persons_written']:,}",
                  f"{g['images_rejected']:,}",
                  f"{g['persons_rejected']:,} (+{g['persons_in_rejected_images']:,} in rejected images)")
    console.print(t)
    if stats["reject_reasons"]:
        r = Table(title="Reject reasons", title_justify="left")
        for c in ("reason", "images", "persons", "persons in rejected images"):
            r.add_column(c, justify="left" if c == "reason" else "right")
        for reason, c in stats["reject_reasons"].items():
            r.add_row(reason, f"{c.get('images', 0):,}", f"{c.get('persons', 0):,}", f"{c.get('persons_in_images', 0):,}")
        console.print(r)
    console.print(_bins_table("Persons per image", stats["persons_per_image"], "images"))
    d, a = stats["distance_m"], stats["altitude_m"]
    console.print(_bins_table(f"Pelvis distance |pelvis| (m), {d['persons_with_transl']:,} persons with has_transl",
                              d["bins"]))
    console.print(_bins_table(f"Pelvis altitude -pelvis_y (m), {a['persons_with_transl']:,} persons with has_transl",
                              a["bins"]))
    b = stats["box_height_px"]
    console.print(_bins_table("bbox_body height (px): " + _fmt({k: v for k, v in b.items() if k != "bins"}), b["bins"]))
    console.print(_bins_table("Truncation", stats["truncation"]))
    console.print(_bins_table("Occlusion", stats["occlusion"]))
    console.print(f"focal length fx (px): {_fmt(stats['focal_px'])}")
    console.print(f"horizontal field of view (deg): {_fmt(stats['fov_deg'])}")
    console.print(f"reprojection error (px): {_fmt(stats['reproj_error_px'], '.2e')}")  # sub-pixel: show digits
    console.print(f"3D joint error (m): {_fmt(stats['joints3d_error_m'], '.2e')}")
    sup = ", ".join(f"{k} {v:,}" for k, v in stats["supervision"].items())
    console.print(f"supervision over {stats['persons']:,} persons: {sup}")


@interruptible("pmmd-inspect")
def main(argv: list[str] | None = None) -> int:
    from pmmd.cli import HelpFormatter, OneLineParser

    ap = OneLineParser(prog="pmmd-inspect", description=__doc__, formatter_class=HelpFormatter)
    ap.add_argument("paths", nargs="+", help="shard folders (searched recursively) or shard files")
    ap.add_argument("--verify", action="store_true", help="check checksums, schema and that every blob decodes")
    ap.add_argument("--plot", metavar="OUT.png", help="write histograms to this PNG")
    ap.add_argument("--json", metavar="OUT.json", help="write the statistics as JSON")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    for opt, path, kinds in (("--plot", args.plot, (".png", ".pdf", ".svg", ".jpg")), ("--json", args.json, (".json",))):
        if path is None:
            continue
        if Path(path).suffix.lower() not in kinds:
            ap.error(f"{opt} {path}: give a file name ending in {' / '.join(kinds)}")
        if not Path(path).resolve().parent.is_dir():
            ap.error(f"{opt} {path}: folder {Path(path).resolve().parent} does not exist")
    from pmmd.shards import inspect as I  # h5py, OpenCV: only once the arguments are checked

    console = Console()
    progress = not args.no_progress
    problems: list[str] = []
    if args.verify:  # first, so that every bad file is named even when the statistics cannot be read
        try:
            problems, notes = I.verify(args.paths, progress=progress)
        except (FileNotFoundError, ValueError, OSError) as e:
            Console(stderr=True).print(f"[red]cannot read shards:[/red] {e}", highlight=False, soft_wrap=True)
            return 2
        for n in notes:
            console.print(f"[yellow]note:[/yellow] {n}", highlight=False, soft_wrap=True)
        for p in problems:
            console.print(f"[red]FAIL[/red] {p}", highlight=False, soft_wrap=True)  # whole lines: paths stay greppable
    try:
        stats = I.collect(args.paths, progress=progress)
    except (FileNotFoundError, ValueError, OSError) as e:
        Console(stderr=True).print(f"[red]cannot read shards:[/red] {e}", highlight=False, soft_wrap=True)
        if problems:
            console.print(f"[red]verify: {len(problems)} problem(s)[/red]")
        return 1 if problems else 2
    render(stats, console)
    try:
        if args.json:
            write_json(args.json, {k: v for k, v in stats.items() if k != "arrays"}, end="", indent=2)
        if args.plot:
            I.plot(stats, args.plot)
            console.print(f"wrote {args.plot}")
    except OSError as e:  # e.g. the disk filled up: the statistics are printed, the file is not written
        Console(stderr=True).print(f"[red]cannot write:[/red] {e}", highlight=False, soft_wrap=True)
        return 1
    if args.verify:
        if problems:
            console.print(f"[red]verify: {len(problems)} problem(s)[/red]")
            return 1
        console.print("[green]verify: OK[/green]")
    return 0


if __name__ == "__main__":
    sys.exit(main())
