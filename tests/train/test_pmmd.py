"""The shipped recipes with the PMMD model itself (model_small, shrunk batches): Step-1 -> Step-2 chaining,
checkpoints that pmmd.model.load_checkpoint reads, exact resume of PMMD's own random draws (RoI sampling)."""

import json
import shutil
from pathlib import Path

import pytest
import torch

from pmmd.cli.train import main


pytestmark = pytest.mark.usefixtures("one_thread")

SMALL = ["model=model_small", "batch_size=1", "micro_batch=1", "amp=off", "data.num_workers=0",
         "data.augment_overrides.maps=warp", "optim.warmup_steps=0", "log.tensorboard=false",
         "checkpoint.every_steps=0"]


def _records(run: Path) -> list[dict]:
    return [json.loads(s) for s in (run / "log.jsonl").read_text().splitlines()]


def _params(state: dict, model) -> dict:
    names = {n for n, _ in model.named_parameters()}
    return {k: v for k, v in state.items() if k in names}


def test_step1_then_step2_from_its_checkpoint(tmp_path, capsys, agora_sample, pw3d_sample):
    from pmmd.model.checkpoint import load_checkpoint

    from torchvision.ops.misc import FrozenBatchNorm2d

    from tests.helpers.model import write_imagenet_resnet

    data = ["--data", f"agora={agora_sample}", "--data", f"3dpw={pw3d_sample}"]
    s1 = tmp_path / "step1"
    rc = main(["train_step1", *SMALL, "max_steps=1", *data, "--out", str(s1), "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "give --backbone-weights FILE" in err, err
    assert "resnet18-f37072fd.pth" in err and "--from-scratch" in err and not s1.exists()
    write_imagenet_resnet(tmp_path / "resnet18.pth")  # random values, torchvision's key names
    assert main(["train_step1", *SMALL, "max_steps=1", *data, "--out", str(s1), "--no-progress",
                 "--backbone-weights", str(tmp_path / "resnet18.pth")]) == 0
    assert "100 of 100 trunk tensors loaded, 0 missing, 0 unexpected; unused: fc.weight, fc.bias" in \
        capsys.readouterr().out
    start = _records(s1)[0]
    assert start["event"] == "start" and start["backbone_weights"]["loaded"] == 100
    assert start["backbone_weights"]["sha256"] and start["backbone_weights"]["unused"] == ["fc.weight", "fc.bias"]
    logged = [r for r in _records(s1) if "train/loss" in r]
    assert len(logged) == 1 and logged[0]["step"] == 1  # log.every_steps 10: the last step is always logged
    terms = {k for k in logged[0] if k.startswith("train/loss_")}
    assert {"train/loss_j2d", "train/loss_betas", "train/loss_mask"} <= terms
    assert not terms & {"train/loss_depth", "train/loss_trans", "train/loss_vert_global"}  # global terms off

    rc = main(["train_step2", *SMALL, *data, "--out", str(tmp_path / "noinit")])
    assert rc == 2 and "give --init" in capsys.readouterr().err

    s2 = tmp_path / "step2"
    # lr 0: Step 2's parameters stay exactly the ones it started from, which must be Step 1's final ones
    assert main(["train_step2", *SMALL, "max_steps=1", "optim.lr=0", *data, "--init", str(s1), "--out", str(s2),
                 "--no-progress"]) == 0
    rec = _records(s2)
    assert rec[0]["event"] == "start" and rec[0]["init"] == str(s1)
    terms2 = {k for r in rec if "train/loss" in r for k in r}
    assert {"train/loss_depth", "train/loss_trans", "train/loss_vert_global"} <= terms2
    model = load_checkpoint(s2 / "checkpoints" / "final.pt")  # pmmd-predict / pmmd-eval read it like this
    assert isinstance(model.backbone.body.bn1, FrozenBatchNorm2d)  # Step 2 keeps Step 1's ImageNet practice
    assert model.config["backbone"]["trainable_layers"] == 3
    a = _params(torch.load(s1 / "checkpoints" / "final.pt", weights_only=True)["model"], model)
    b = _params(torch.load(s2 / "checkpoints" / "final.pt", weights_only=True)["model"], model)
    assert a.keys() == b.keys() and len(a) > 100 and all(torch.equal(a[k], b[k]) for k in a)
    assert model.config["backbone"]["name"] == "resnet18" and model.config["losses"]["depth"] > 0


def test_pmmd_resume_is_exact(tmp_path, agora_sample, pw3d_sample):
    """Resuming PMMD after step 1 gives step 2 bitwise: its RoI sampling and dropout draws are restored."""
    from pmmd.train import load_recipe
    from pmmd.train.build import build
    from pmmd.train.data import build_datasets
    from pmmd.train.loop import Trainer

    cfg = load_recipe("train_step1", [*SMALL, "max_steps=2", "checkpoint.every_steps=1", "deterministic=true",
                                      "log.every_steps=1", "data.epoch_samples=4"])
    sets = {"agora": agora_sample, "3dpw": pw3d_sample}

    def trainer(out):
        model, mcfg = build(cfg)
        return Trainer(cfg, model, mcfg, build_datasets(cfg, sets), out, progress=False)

    a, b = tmp_path / "a", tmp_path / "b"
    trainer(a).fit()
    (b / "checkpoints").mkdir(parents=True)
    shutil.copy(a / "checkpoints" / "step-00000001.pt", b / "checkpoints")
    trainer(b).fit(resume=True)  # step 2 again, from the step-1 checkpoint
    runs = []
    for run in (a, b):
        by_step = {}
        for r in _records(run):
            if "train/loss" in r:
                by_step[r["step"]] = {k: v for k, v in r.items() if k.startswith("train/loss")}
        runs.append(by_step)
    assert sorted(runs[0]) == [1, 2] and sorted(runs[1]) == [2] and runs[1][2] == runs[0][2]
    assert any(r.get("event") == "resume" and r["step"] == 1 for r in _records(b))
    sa = torch.load(a / "checkpoints" / "final.pt", weights_only=True)["model"]
    sb = torch.load(b / "checkpoints" / "final.pt", weights_only=True)["model"]
    assert all(torch.equal(sa[k], sb[k]) for k in sa)


def test_validation_line_summary_export_and_run_folder_checkpoints(tmp_path, capsys, agora_sample, pw3d_sample):
    from pmmd.cli.eval import main as eval_main
    from pmmd.cli.predict import main as predict_main
    from pmmd.model.checkpoint import load_checkpoint

    run = tmp_path / "run"
    assert main(["train_tiny", *SMALL, "epochs=1", "data.epoch_samples=2", "validation.max_samples=2",
                 "validation.micro_batch=1", "validation.images=0", "--data", f"agora={agora_sample}",
                 "--data", f"3dpw={pw3d_sample}", "--val", f"agora={agora_sample}", "--out", str(run),
                 "--no-progress"]) == 0
    cap = capsys.readouterr()
    assert len([s for s in cap.err.splitlines() if s.startswith("pmmd-train: validation at step 2: loss ")]) == 1
    lines = [s for s in cap.out.splitlines() if s.startswith("pmmd-train: ")]
    ck = run / "checkpoints"
    assert lines[-3] == "pmmd-train: finished after 2 steps", lines
    assert lines[-2].startswith("pmmd-train: best step 2 (gpve ") and ": loss " in lines[-2] and "recall" in lines[-2]
    assert f"weights: {ck / 'best.pt'} (step 2), {ck / 'final.pt'} (step 2)" in lines[-1]

    assert main(["export", str(run), "--out", str(tmp_path / "w.pt")]) == 0
    cap = capsys.readouterr()
    assert f"using {ck / 'best.pt'} (the best validation checkpoint)" in cap.err and "(step 2)" in cap.out
    weights = torch.load(tmp_path / "w.pt", weights_only=True)
    assert set(weights) == {"model", "config", "format", "sha256"}
    full = torch.load(ck / "best.pt", weights_only=True)
    assert weights["config"] == full["config"] and all(torch.equal(v, full["model"][k])
                                                       for k, v in weights["model"].items())
    assert load_checkpoint(tmp_path / "w.pt").config == full["config"]

    assert predict_main(["--data", str(agora_sample), "--checkpoint", str(run), "--out", str(tmp_path / "pred"),
                         "--no-render"]) == 0
    assert f"pmmd-predict: {run}: using {ck / 'best.pt'}" in capsys.readouterr().err
    (ck / "best.pt").unlink()
    assert eval_main(["--data", str(agora_sample), "--checkpoint", str(run), "--out", str(tmp_path / "eval")]) == 0
    assert f"pmmd-eval: {run}: using {ck / 'final.pt'} (the run's last one)" in capsys.readouterr().err
    for p in ck.iterdir():
        p.unlink()
    assert main(["export", str(run), "--out", str(tmp_path / "w2.pt")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "without checkpoints/best.pt or checkpoints/final.pt" in err, err
    assert predict_main(["--data", str(agora_sample), "--checkpoint", str(run), "--out", str(tmp_path / "p2")]) == 2
    assert "without checkpoints/best.pt" in capsys.readouterr().err
