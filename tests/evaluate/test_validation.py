"""pmmd.evaluate.validation_metrics: the metrics the trainer selects its best checkpoint by (GPVE), on loader
samples, through the same evaluator as pmmd-eval."""

from types import SimpleNamespace

import numpy as np
import torch

from pmmd.data import Step2Dataset
from pmmd.evaluate import validation_metrics

PERSON = ("global_orient", "body_pose", "betas", "transl", "pelvis")


class Oracle(torch.nn.Module):
    """Predicts the GT of the sample whose image it is given (optionally moved by ``offset`` metres)."""

    def __init__(self, dataset, offset=(0.0, 0.0, 0.0)):
        super().__init__()
        self.samples = [dataset[i] for i in range(len(dataset))]
        self.offset = np.asarray(offset)
        self.bodies = SimpleNamespace(smpl_dir=None, standin=True)

    def predict(self, images, K):
        out = []
        for img in images:
            _, t = next(s for s in self.samples if np.array_equal(s[0].permute(1, 2, 0).numpy(), img))
            keep = t["is_valid"].numpy() & t["has_smpl"].numpy()
            out.append([{"bbox": t["boxes"][k].numpy(), "score": 1.0, "gender": ("neutral", "male", "female")[int(t["gender"][k])],
                         **{f: t[f][k].numpy().astype(np.float64) + (self.offset if f in ("transl", "pelvis") else 0)
                            for f in PERSON}} for k in np.flatnonzero(keep)])
        return out


def test_gt_scores_zero_and_an_offset_scores_the_offset(agora_sample):
    base = Step2Dataset(agora_sample)
    base.set_epoch(0)  # the same augmentation at every read
    ds = torch.utils.data.Subset(base, range(3))
    m = validation_metrics(Oracle(ds), ds, "cpu")
    assert m["f1"] == 1.0 and m["recall"] == 1.0 and m["gpve"] < 1e-3 and m["gpe"] < 1e-3
    m = validation_metrics(Oracle(ds, offset=(0.0, 0.0, 0.25)), ds, "cpu")
    assert abs(m["gpe"] - 250.0) < 1e-3 and abs(m["gpve"] - 250.0) < 1e-3 and m["pa_mpjpe"] < 1e-3


def test_the_trainer_selects_by_gpve_of_the_real_model(agora_sample):
    from pmmd.model import build_model
    from pmmd.train.validate import evaluation_metrics

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        ds = torch.utils.data.Subset(Step2Dataset(agora_sample), range(2))
        model = build_model("model_small")
        model.train()
        m = evaluation_metrics(model, ds, torch.device("cpu"))
    finally:
        torch.set_num_threads(threads)
    assert set(m) >= {"gpve", "gpe", "recall", "f1"} and model.training  # mode restored
    assert m["gpve"] > 0 and 0.0 <= m["recall"] <= 1.0
