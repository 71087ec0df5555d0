"""``merge``: check a shard folder is complete and write ``manifest.json`` and ``rejects.jsonl`` beside the shards."""

from __future__ import annotations

import hashlib
import json
import os
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

import pmmd
from pmmd.io import TEMP_SUFFIX, atomic_path, sha256_file, temp_pid, write_text
from pmmd.locks import pid_alive
from pmmd.shards import schema as S
from pmmd.shards.ledger import ledger_line, write_ledger
from pmmd.shards.outdir import check_shard_names, shard_index, verify_checksums
from pmmd.shards.reader import open_shard, read_dataset, read_rejects, recorded_crcs, shard_attrs

COUNT_KEYS = (
    "images_seen", "images_written", "images_rejected",
    "persons_seen", "persons_written", "persons_rejected", "persons_in_rejected_images",
)


def shard_index_of(path: Path) -> int:
    """``shard-00042.h5`` -> 42 (ValueError for a name pmmd does not write)."""
    i = shard_index(path.name)
    if i is None:
        raise ValueError(f"{path}: not a shard name pmmd writes")
    return i


def format_ranges(indices: list[int]) -> str:
    """[1, 2, 3, 7] -> '1-3, 7'."""
    out, run = [], []
    for i in sorted(indices):
        if run and i == run[-1] + 1:
            run.append(i)
            continue
        if run:
            out.append(f"{run[0]}-{run[-1]}" if len(run) > 1 else f"{run[0]}")
        run = [i]
    if run:
        out.append(f"{run[0]}-{run[-1]}" if len(run) > 1 else f"{run[0]}")
    return ", ".join(out)


def manifest_text(obj: Any) -> str:
    return json.dumps(obj, indent=2, sort_keys=True, allow_nan=False) + "\n"


def ledger_sha256(rows: list[dict[str, Any]]) -> str:
    """sha256 of the ``rejects.jsonl`` that :func:`write_ledger` writes for ``rows`` (recorded in the manifest)."""
    h = hashlib.sha256()
    for row in rows:
        h.update(ledger_line(row).encode("utf-8"))
    return h.hexdigest()


def read_manifest(folder: str | os.PathLike) -> dict[str, Any]:
    return json.loads((Path(folder) / S.MANIFEST).read_text(encoding="utf-8"))


def error_stats(values: np.ndarray) -> dict[str, Any]:
    """count / mean / median / p90 / max of the finite values (None where there are none)."""
    v = np.asarray(values, np.float64)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return dict(dict.fromkeys(S.SELFCHECK_STATS), count=0)
    return dict(count=int(v.size), mean=float(v.mean()), median=float(np.median(v)), p90=float(np.percentile(v, 90)),
                max=float(v.max()))


def selfcheck_summary(spec: dict[str, Any], figures: dict[str, np.ndarray]) -> dict[str, Any]:
    """The manifest's ``selfcheck``: statistics of every per-person self-check field (``figures``: manifest key ->
    values over the written persons) with the spec's description of that figure, plus the spec's other entries."""
    desc = spec.get("selfcheck", {})
    out = {k: v for k, v in desc.items() if k not in S.SELFCHECK_FIELDS}
    for key, values in figures.items():
        out[key] = dict(error_stats(values), **desc.get(key, {}))
    return out


def remove_stale_merge_temps(out: Path) -> list[Path]:
    """Remove the temporary ledger / manifest files that killed merges of *this host* left (their pid is gone);
    another host's are left alone: its pids cannot be checked from here (they are hidden files no reader opens)."""
    removed = []
    for p in sorted(out.glob(f".*{TEMP_SUFFIX}")):
        pid = temp_pid(p.name, S.LEDGER) or temp_pid(p.name, S.MANIFEST)
        if pid is not None and pid != os.getpid() and not pid_alive(pid):
            p.unlink(missing_ok=True)
            removed.append(p)
    return removed


def merge(out_dir: str | os.PathLike, *, progress: bool = True) -> dict[str, Any]:
    """Check every unit 0..n-1 has its shard, then write ``manifest.json`` and ``rejects.jsonl``; return the manifest.

    Everything in the manifest comes from the shards (the self-check descriptions from their spec), so a manual
    ``python -m pmmd.shards merge OUT`` after ``--part`` runs writes the same manifest as the run that completes the
    set. Every shard is first checked against the checksum recorded when it was written (its ``.sha256`` sidecar;
    for a shard without one, the existing manifest's entry), so a corrupted shard is refused, never blessed. A folder
    whose manifest and ledger already say exactly this is left untouched (so a complete read-only folder merges).
    Raises ``ValueError`` naming the missing units, bad files, or shards from different conversions in one folder.

    Safe on network file systems and against a crash at any point: ``rejects.jsonl`` and then ``manifest.json``
    (the commit point: a folder without it is unmerged) are each written to a temporary file beside them, fsync'd
    and renamed within the folder; a merge run again after a crash rewrites both. Merges running at once (two last
    parts finishing together) write the same bytes.
    """
    out = Path(out_dir)
    files = sorted(out.glob(S.SHARD_GLOB))
    if not files:
        raise FileNotFoundError(f"no {S.SHARD_GLOB} in {out}")
    check_shard_names(out, None)
    old_text = (out / S.MANIFEST).read_text(encoding="utf-8") if (out / S.MANIFEST).exists() else None
    try:
        recorded = {e["file"]: e["sha256"] for e in json.loads(old_text)["shards"]} if old_text else {}
    except (ValueError, KeyError, TypeError):
        recorded = {}
    digests = verify_checksums(files, recorded)
    shards, ledger, seen_sources = [], [], Counter()
    figures: dict[str, list[np.ndarray]] = {k: [] for k in S.SELFCHECK_FIELDS}
    totals: dict[str, Any] = {k: 0 for k in COUNT_KEYS}
    ref: dict[str, Any] | None = None
    for p in tqdm(files, desc="merge: reading shards", unit="shard", disable=not progress):
        with open_shard(p) as f:
            a = shard_attrs(f)
            crcs = recorded_crcs(f)
            rejects = read_rejects(f)
            for key, name in S.SELFCHECK_FIELDS.items():
                if f"{S.G_PERSONS}/{name}" in f:  # fields a shard's schema predates hold no figures
                    figures[key].append(read_dataset(f, f"{S.G_PERSONS}/{name}", crcs))
            seen_sources.update(read_dataset(f, S.D_SOURCE, crcs))
        seen_sources.update(r["source"] for r in rejects if r["person_id"] is None)
        key = dict(spec=a["spec"], num_units=a["unit"]["num_units"], units_sha256=a["unit"]["units_sha256"],
                   schema_version=a["schema_version"])
        if ref is None:
            ref = key
        elif key != ref:
            diff = sorted(k for k in key if key[k] != ref[k])
            raise ValueError(f"{p.name} comes from a different conversion than {files[0].name} (differs in {diff})")
        idx = shard_index_of(p)
        if idx != a["unit"]["index"]:
            raise ValueError(f"{p.name} holds unit {a['unit']['index']}")
        c = a["counts"]
        shards.append(dict(
            file=p.name, unit=idx, unit_label=a["unit"]["label"], images=int(a["num_images"]),
            persons=int(a["num_persons"]), bytes=p.stat().st_size, sha256=digests[p],
            **{k: c[k] for k in ("images_rejected", "persons_rejected", "persons_in_rejected_images")},
        ))
        ledger.extend(dict(unit=idx, **r) for r in rejects)
        if c["images_written"] != a["num_images"] or c["persons_written"] != a["num_persons"]:
            raise ValueError(f"{p.name}: stored counts disagree with its content")
        for k in COUNT_KEYS:
            totals[k] += int(c[k])
    n = ref["num_units"]
    present = {s["unit"] for s in shards}
    missing = sorted(set(range(n)) - present)
    extra = sorted(present - set(range(n)))
    if missing or extra:
        raise ValueError(
            f"{out}: shards incomplete: missing units [{format_ranges(missing)}] of {n}"
            + (f"; unexpected units [{format_ranges(extra)}]" if extra else "")
        )
    dup = sorted(s for s, c in seen_sources.items() if c > 1)
    if dup:
        raise ValueError(f"{len(dup)} source images appear in more than one unit (written or rejected), e.g. {dup[:5]}")

    totals["rejects_by_reason"] = dict(sorted(Counter(r["reason"] for r in ledger).items()))
    if totals["images_seen"] != totals["images_written"] + totals["images_rejected"] or totals["persons_seen"] != (
        totals["persons_written"] + totals["persons_rejected"] + totals["persons_in_rejected_images"]
    ):
        raise ValueError(f"totals do not reconcile: {totals}")
    spec = ref["spec"]
    manifest = dict(
        format="pmmd-shards-manifest",
        schema_version=int(ref["schema_version"]),  # the shards' (all equal): a schema-3 output re-merges as 3
        pmmd_version=pmmd.__version__,
        dataset=spec["dataset"],
        split=spec["split"],
        joints2d_format=spec["joints2d_format"],
        joints3d_format=spec["joints3d_format"],
        num_joints2d=spec["num_joints2d"],
        num_joints3d=spec["num_joints3d"],
        options={
            **spec["options"],
            **{k: spec[k] for k in ("jpeg_quality", "max_long_side", "depth_codec", "instance_codec")},
        },
        body_model=spec["body_model"],
        units=dict(count=n, sha256=ref["units_sha256"]),
        shards=shards,
        totals=totals,
        selfcheck=selfcheck_summary(spec, {k: np.concatenate(v) if v else np.zeros(0) for k, v in figures.items()}),
        ledger=S.LEDGER,
        ledger_sha256=ledger_sha256(ledger),
    )
    text = manifest_text(manifest)
    lp = out / S.LEDGER
    if text == old_text and lp.exists() and sha256_file(lp) == manifest["ledger_sha256"]:
        return manifest  # already merged: nothing to write
    remove_stale_merge_temps(out)
    with atomic_path(lp) as tmp:
        write_ledger(tmp, ledger)
    write_text(out / S.MANIFEST, text)
    return manifest
