"""What a GPU must confirm, in one run of at most 10 minutes on one card, printed as one table.

1. **model step**: the full model (``model_pmmd``, stand-in body model, random ResNet-50 trunk) on 512 x 832
   Step-2 canvases of the built-in AGORA sample: forward + backward + Adam under bf16 autocast, samples/s and peak
   memory.
2. **deferred maps**: ``maps: deferred`` drawn on the GPU (:class:`pmmd.augment.deferred.DeferredMaps`) against the
   CPU loader's ``maps: render`` targets of the same samples and seeds: depth max |difference|, instance and mask
   pixels that differ.
3. **cp_roi_align**: :func:`pmmd.model.cp_roi_align.cp_roi_align` on the GPU against torchvision's CUDA
   ``roi_align`` (``aligned=True``) on the same square RoIs inside the canvas (where Center-Padding pads nothing,
   the two compute the same samples), and against itself on the CPU: max |difference|; and both speeds.
4. **learning run**: ``pmmd-train train_tiny`` at the full canvas on the GPU for ``--steps`` steps, then
   ``pmmd-eval --checkpoint`` of the run on the same shards: first and last training loss, F1, GPE.

``--dry-run`` runs every section on the CPU with the small model on 256 x 416 canvases (the deferred maps at
512 x 832), one step and batch 1, so the script cannot rot
(``tests/test_gpu_check.py`` runs it); its numbers mean nothing. Without ``--dry-run`` a missing CUDA device is a
one-line error.

    bash benchmarks/gpu_check.sh [--dry-run] [--steps 60] [--batch 8] [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CANVAS = {False: (512, 832), True: (256, 416)}  # the paper's canvas; the dry run's (quarter the pixels)


def sample_shards(folder: Path) -> Path:
    import contextlib
    import io

    from pmmd.cli.prepare import main as prepare

    out = folder / "agora"
    with contextlib.redirect_stdout(io.StringIO()):
        code = prepare(["agora", "--sample", "--out", str(out), "--no-progress"])
    if code != 0:
        raise SystemExit("gpu_check: could not convert the built-in AGORA sample")
    return out


def sync(device) -> None:
    import torch

    if device.type == "cuda":
        torch.cuda.synchronize(device)


def recipe(canvas: tuple[int, int], model: str = "model_pmmd") -> dict:
    """A Step-2 recipe on ``canvas`` with ``model`` and pmmd's stand-in body model: its augmentation and model
    configs (:func:`pmmd.train.config.augment_config`, :func:`pmmd.train.build.model_config`) carry the canvas and
    its canonical focal as a training run's do."""
    from pmmd.train.config import load_recipe

    return load_recipe(None, [f"canvas=[{canvas[0]}, {canvas[1]}]", f"model={model}", "model.body_model.standin=true"])


def model_step(shards: Path, device, dry: bool, batch: int, steps: int) -> list[tuple[str, str]]:
    import torch

    from pmmd.data import Step2Dataset, collate, to_device
    from pmmd.model import build_model
    from pmmd.train.build import model_config
    from pmmd.train.config import augment_config

    cfg = recipe(CANVAS[dry], "model_small" if dry else "model_pmmd")
    model = build_model(model_config(cfg)).to(device).train()
    opt = torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=1e-5)
    ds = Step2Dataset(str(shards), augment_config(cfg), seed=1)
    images, targets = collate([ds[i % len(ds)] for i in range(batch)])
    images, targets = images.to(device), to_device(targets, device)
    amp = torch.autocast(device.type, dtype=torch.bfloat16, enabled=device.type == "cuda")

    def step() -> float:
        opt.zero_grad(set_to_none=True)
        with amp:
            loss = sum(model(images, targets).values())
        loss.backward()
        opt.step()
        return float(loss.detach())

    step()  # warm-up: cuDNN autotuning, allocator
    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats(device)
    sync(device)
    t = time.perf_counter()
    for _ in range(steps):
        loss = step()
    sync(device)
    dt = (time.perf_counter() - t) / steps
    rows = [("model step: config", "model_small" if dry else "model_pmmd (stand-in bodies)"),
            ("model step: canvas x batch", f"{tuple(images.shape[-2:])} x {batch}"),
            ("model step: samples/s (fwd + bwd + Adam, bf16 on CUDA)", f"{batch / dt:.2f}"),
            ("model step: loss finite", str(bool(torch.isfinite(torch.tensor(loss)))))]
    if device.type == "cuda":
        rows.append(("model step: peak memory (GiB)", f"{torch.cuda.max_memory_allocated(device) / 2 ** 30:.2f}"))
    return rows


def deferred_maps(shards: Path, device, n: int) -> list[tuple[str, str]]:
    import torch

    from pmmd.data import Step2Dataset, collate, to_device
    from pmmd.train.config import augment_config
    from pmmd.train.targets import maps_for

    cfg = augment_config(recipe(CANVAS[False]))
    cpu = Step2Dataset(str(shards), cfg, seed=5)
    dev = Step2Dataset(str(shards), dict(cfg, maps="deferred"), seed=5)
    draw = maps_for(torch.nn.Module(), {"agora": dev})
    depth_err, inst_diff, mask_diff, pixels = 0.0, 0, 0, 0
    for i in range(min(n, len(cpu))):
        (_, ta), (ib, tb) = cpu[i], dev[i]
        images, targets = collate([(ib, tb)])
        images, targets = images.to(device), to_device(targets, device)
        got = draw(images, targets, device)[0]
        d = (got["depth"].cpu() - ta["depth"]).abs()
        depth_err = max(depth_err, float(d.max()))
        inst_diff += int((got["instance"].cpu() != ta["instance"]).sum())
        mask_diff += int((got["masks"].cpu() != ta["masks"]).sum())
        pixels += ta["instance"].numel()
    return [("deferred maps: images compared", str(min(n, len(cpu)))),
            ("deferred maps: depth max abs(GPU - CPU loader) (m)", f"{depth_err:.2e}"),
            ("deferred maps: instance / mask pixels that differ", f"{inst_diff} / {mask_diff} of {pixels}")]


def roi_align_check(device, reps: int) -> list[tuple[str, str]]:
    import torch
    from torchvision.ops import roi_align

    from pmmd.model.cp_roi_align import cp_roi_align, square_rois

    g = torch.Generator().manual_seed(0)
    H, W, k = 512, 832, 256
    feats = torch.randn(2, 256, H // 4, W // 4, generator=g)
    h = 20 + 150 * torch.rand(k, generator=g)
    w = h / (1 + 2.5 * torch.rand(k, generator=g))
    cx, cy = 100 + (W - 200) * torch.rand(k, generator=g), 100 + (H - 200) * torch.rand(k, generator=g)
    boxes = torch.stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2], 1)
    index = (torch.arange(k) % 2).float()[:, None]
    rois, squares = torch.cat([index, boxes], 1), torch.cat([index, square_rois(boxes)], 1)
    valid = torch.tensor([[0.0, 0.0, W, H]] * 2)
    on_cpu = cp_roi_align(feats, rois, 14, 0.25, 2, valid)
    f, r, s, v = feats.to(device), rois.to(device), squares.to(device), valid.to(device)

    def timed(fn) -> tuple[float, torch.Tensor]:
        fn()
        sync(device)
        t = time.perf_counter()
        for _ in range(reps):
            out = fn()
        sync(device)
        return (time.perf_counter() - t) / reps * 1e3, out

    t_cp, cp = timed(lambda: cp_roi_align(f, r, 14, 0.25, 2, v))
    t_tv, tv = timed(lambda: roi_align(f, s, 14, 0.25, 2, aligned=True))
    return [("cp_roi_align: max abs(cp - torchvision roi_align), same squares", f"{float((cp - tv).abs().max()):.2e}"),
            ("cp_roi_align: max abs(device - CPU)", f"{float((cp.cpu() - on_cpu).abs().max()):.2e}"),
            ("cp_roi_align: ms, cp / torchvision (256 RoIs, 256 ch)", f"{t_cp:.2f} / {t_tv:.2f} = {t_cp / t_tv:.2f}")]


def learning_run(shards: Path, work: Path, dry: bool, steps: int) -> list[tuple[str, str]]:
    env = dict(os.environ)
    if dry:
        env["CUDA_VISIBLE_DEVICES"] = ""  # the dry run stays on the CPU
    run = work / "run"
    bin_dir = Path(sys.executable).parent
    canvas = CANVAS[dry]
    train = [str(bin_dir / "pmmd-train"), "train_tiny", "--data", f"agora={shards}", "--out", str(run),
             f"max_steps={steps}", "epochs=1000", "validation.every_epochs=null", f"canvas=[{canvas[0]}, {canvas[1]}]",
             "--no-progress"]
    r = subprocess.run(train, env=env, capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(f"gpu_check: the learning run failed: {(r.stderr.strip().splitlines() or ['?'])[-1]}")
    losses = [json.loads(line)["train/loss"] for line in (run / "log.jsonl").read_text().splitlines()
              if '"train/loss"' in line]
    ev = work / "eval"
    r = subprocess.run([str(bin_dir / "pmmd-eval"), "--data", str(shards), "--checkpoint", str(run), "--out", str(ev),
                        "--no-plots", "--no-progress"] + (["--device", "cuda"] if not dry else []),
                       env=env, capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(f"gpu_check: pmmd-eval of the run failed: {(r.stderr.strip().splitlines() or ['?'])[-1]}")
    metrics = json.loads((ev / "metrics.json").read_text())["methods"][0]["matchers"]["agora"]
    return [("learning run: steps (train_tiny)", f"{steps} at {canvas[0]} x {canvas[1]}"),
            ("learning run: train loss first -> last", f"{losses[0]:.2f} -> {losses[-1]:.2f}"),
            ("learning run: F1 / GPE (mm) on its own shards",
             f"{_fmt(metrics.get('f1'), '.2f')} / {_fmt(metrics.get('errors_mm', {}).get('gpe'), '.0f')}")]


def _fmt(value, spec: str) -> str:
    return "none (no match)" if value is None else format(value, spec)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dry-run", action="store_true", help="every section on the CPU, small and short")
    ap.add_argument("--steps", type=int, default=60, help="learning-run steps (default %(default)s)")
    ap.add_argument("--batch", type=int, default=8, help="model-step batch (default %(default)s)")
    ap.add_argument("--out", help="also write the table as JSON to OUT/gpu_check.json")
    args = ap.parse_args(argv)
    import torch

    if not args.dry_run and not torch.cuda.is_available():
        print("gpu_check: no CUDA device (use --dry-run to check the script on the CPU)", file=sys.stderr)
        return 2
    device = torch.device("cpu" if args.dry_run else "cuda")
    rows = [("device", torch.cuda.get_device_name(device) if device.type == "cuda" else "cpu (dry run)"),
            ("torch / CUDA", f"{torch.__version__} / {torch.version.cuda}"),
            ("load average", " ".join(f"{v:.2f}" for v in os.getloadavg()))]
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="pmmd-gpu-check-") as tmp:
        work = Path(tmp)
        shards = sample_shards(work)
        sections = [
            ("model step", lambda: model_step(shards, device, args.dry_run, 1 if args.dry_run else args.batch,
                                              1 if args.dry_run else 10)),
            ("deferred maps", lambda: deferred_maps(shards, device, 2 if args.dry_run else 8)),
            ("cp_roi_align", lambda: roi_align_check(device, 1 if args.dry_run else 20)),
            ("learning run", lambda: learning_run(shards, work, args.dry_run, 1 if args.dry_run else args.steps)),
        ]
        for name, section in sections:
            t = time.perf_counter()
            rows += section()
            rows.append((f"{name}: section wall time (s)", f"{time.perf_counter() - t:.1f}"))
    rows.append(("wall time (s)", f"{time.perf_counter() - t0:.0f}"))
    width = max(len(k) for k, _ in rows)
    print(f"| {'check'.ljust(width)} | value |\n|{'-' * (width + 2)}|-------|")
    for k, v in rows:
        print(f"| {k.ljust(width)} | {v} |")
    if args.out:
        Path(args.out).mkdir(parents=True, exist_ok=True)
        (Path(args.out) / "gpu_check.json").write_text(json.dumps(dict(rows), indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
