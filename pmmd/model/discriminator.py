"""HMR / CRMH's SMPL pose and shape discriminator (optional, off by default: ``discriminator.enabled``) and its
loss terms (``adv``, ``disc``).

Per-joint pose critics share a 1x1-conv embedding of the 23 body rotation matrices, a full-pose critic reads all
embeddings, and a shape critic reads the betas: 23 + 1 + 1 logits. Real samples are the GT parameters of the
batch's SMPL-labelled persons (drawn from the training shards by the loader). Least-squares GAN losses as HMR.
"""

from __future__ import annotations

from typing import Mapping

import torch
from torch import nn
from torch.func import functional_call


class SMPLDiscriminator(nn.Module):
    def __init__(self, num_betas: int = 10, embed: int = 32, hidden: int = 1024) -> None:
        super().__init__()
        self.embed = nn.Sequential(nn.Conv2d(9, embed, 1), nn.ReLU(inplace=True), nn.Conv2d(embed, embed, 1),
                                   nn.ReLU(inplace=True))
        self.joint = nn.Conv2d(embed * 23, 23, 1, groups=23)  # one linear critic per joint
        self.full = nn.Sequential(nn.Linear(embed * 23, hidden), nn.ReLU(inplace=True), nn.Linear(hidden, hidden),
                                  nn.ReLU(inplace=True), nn.Linear(hidden, 1))
        self.shape = nn.Sequential(nn.Linear(num_betas, 10), nn.ReLU(inplace=True), nn.Linear(10, 5),
                                   nn.ReLU(inplace=True), nn.Linear(5, 1))
        self.num_betas = num_betas

    def forward(self, rotmat: torch.Tensor, betas: torch.Tensor) -> torch.Tensor:
        """(K, 24, 3, 3) rotations (root ignored) and (K, 10) betas -> (K, 25) logits."""
        k = len(rotmat)
        e = self.embed(rotmat[:, 1:].reshape(k, 23, 9).transpose(1, 2)[..., None])  # (K, E, 23, 1)
        e = e[..., 0].transpose(1, 2).reshape(k, -1)  # (K, 23 * E), joint-major
        joint = self.joint(e[..., None, None]).flatten(1)
        return torch.cat([joint, self.full(e), self.shape(betas[:, :self.num_betas])], 1)


def adversarial_losses(disc: SMPLDiscriminator, rotmat: torch.Tensor, betas: torch.Tensor,
                       real_rotmat: torch.Tensor, real_betas: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(generator loss, discriminator loss), each reaching only its own side's parameters, so their plain sum
    can be optimised with one optimiser: the generator term sees a detached copy of the critic, the critic
    term detached predictions."""
    frozen = {k: v.detach() for k, v in disc.named_parameters()}
    adv = ((functional_call(disc, frozen, (rotmat, betas)) - 1) ** 2).mean()
    fake = disc(rotmat.detach(), betas.detach())
    if len(real_rotmat):
        real = disc(real_rotmat, real_betas)
        d = ((real - 1) ** 2).mean() + (fake ** 2).mean()
    else:
        d = (fake ** 2).mean()
    return adv, d


def discriminator_losses(disc: SMPLDiscriminator, pred: Mapping[str, torch.Tensor],
                         gt: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """``adv`` and ``disc`` (:func:`adversarial_losses`, unweighted) of the SMPL head's ``rotmat`` / ``betas``
    against the real samples: the GT parameters (:func:`pmmd.model.smpl_head.smpl_targets`) of the SMPL-labelled
    rows."""
    has = gt["has_smpl"]
    adv, d = adversarial_losses(disc, pred["rotmat"], pred["betas"], gt["rotmat"][has], gt["betas"][has, :10])
    return {"adv": adv, "disc": d}
