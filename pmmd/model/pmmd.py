"""PMMD: the two-stage detector with Center-Padding RoI-Align, dense-attention SMPL head, global depth head and
global + local translation heads (paper section 3), with every loss of the paper as a weighted term."""

from __future__ import annotations

import os
from typing import Any

import torch
from torch import nn
from torchvision.models.detection.image_list import ImageList

from pmmd.geometry import matrix_to_axis_angle

from . import smpl_head, translation
from .backbone import build_backbone, resolve_backbone_config
from .bodies import ModelBodies
from .config import load_model_config
from .depth_head import DepthHead, depth_head_loss
from .detector import Normalize, box_losses, build_box_heads, build_rpn, detect, detection_targets
from .discriminator import SMPLDiscriminator, discriminator_losses
from .poolers import CPRoIPooler, valid_boxes_from_masks
from .smpl_head import SMPLHead, mask_targets, predicted_bodies, sample_rois, smpl_losses, smpl_targets
from .translation import TranslationHead, decode_translation, translation_losses, translation_targets

LOSS_NAMES = ("loss_objectness", "loss_rpn_box", "loss_classifier", "loss_box_reg", "loss_depth", "loss_betas",
              "loss_pose", "loss_j3d", "loss_j2d", "loss_mask", "loss_trans", "loss_vert_local",
              "loss_vert_global", "loss_adv", "loss_disc")  # the training output's terms, in its order
PERSON_TERMS = smpl_head.TERMS + translation.TERMS  # the terms of the sampled RoIs (exactly 0 without any)


class PMMD(nn.Module):
    """PMMD (paper section 3): torchvision's two-stage person detector with Center-Padding RoI-Align, the
    dense-attention SMPL head, the global depth head and the global + local translation heads (docs/model.md).

    The input is ``images``, a ``UInt8Tensor[B, 3, H, W]`` of RGB canvases as :func:`pmmd.data.collate` gives them
    (512 x 832 Step-2 canvases or 256 x 256 Step-1 crops). They are normalised inside and never resized, so boxes,
    joints and ``K`` stay in canvas pixels (pixel-corner convention, docs/conventions.md).

    During training, ``model(images, targets)`` reads from each of the B target dicts (:func:`pmmd.data.to_target`;
    P persons, G ignore regions; tensors on any device):

    - ``boxes`` (``FloatTensor[P, 4]``): whole-body boxes xyxy, canvas pixels, not clipped; a person whose box is
      not finite or thinner than 1 px is no target and gets no loss. ``labels`` is not read (every box is a person);
    - ``ignore_boxes`` (``FloatTensor[G, 4]``, optional) and ``ignore_valid`` (``BoolTensor[G]``, optional, from
      :func:`pmmd.data.collate_padded`): regions that are neither positives nor background for the RPN and the box
      head;
    - ``valid_box`` (``FloatTensor[4]``), else ``valid`` (``BoolTensor[H, W]``), else the whole canvas: the image
      content Center-Padding RoI-Align may read;
    - ``global_orient`` (``FloatTensor[P, 3]``), ``body_pose`` (``FloatTensor[P, 69]``): camera-frame axis-angle;
      ``betas`` (``FloatTensor[P, 11]``, the 11th the kid-template weight); ``gender`` (``Int64Tensor[P]``, index
      into :data:`pmmd.record.GENDERS`): the GT body, posed with the record's body model; ``has_smpl``
      (``BoolTensor[P]``);
    - ``pelvis_canonical`` (``FloatTensor[P, 3]``, metres, the canonical camera: f0 = 1000 px, principal point at the
      canvas centre) with ``has_transl`` (``BoolTensor[P]``);
    - ``K`` (``Float64Tensor[3, 3]``): the canvas intrinsics (2D joint and depth losses);
    - ``joints2d_common`` (``FloatTensor[P, 108, 3]``: x, y in canvas pixels, confidence) with
      ``joints2d_common_valid`` (``BoolTensor[P, 108]``) and ``has_joints2d``; ``joints3d_common``
      (``FloatTensor[P, 108, 3]``, metres, camera frame) with ``joints3d_common_valid`` and ``has_joints3d``
      (the common layout, docs/joints.md);
    - ``masks`` (``BoolTensor[P, H, W]``), ``instance`` (``UInt8Tensor[H, W]``; pixels of
      :data:`pmmd.record.INSTANCE_UNLABELLED` are left out of the mask and depth losses) and ``depth``
      (``FloatTensor[H, W]``, metres for ``K``, 0 = background): where a target lacks them the mask / depth loss
      leaves it out (``maps: deferred`` targets get them from :class:`pmmd.augment.deferred.DeferredMaps` first);
    - ``gt_body`` (:data:`pmmd.record.GT_KEY`, optional): GT bodies already posed in this step.

    It returns a ``Dict[str, Tensor]`` of weighted scalar losses in this order (the total is their sum; a term of
    weight 0 is absent): ``loss_objectness``, ``loss_rpn_box``, ``loss_classifier``, ``loss_box_reg``,
    ``loss_depth`` (canonical metres), ``loss_betas``, ``loss_pose``, ``loss_j3d``, ``loss_j2d``, ``loss_mask``,
    ``loss_trans``, ``loss_vert_local``, ``loss_vert_global`` (metres squared), and ``loss_adv`` / ``loss_disc``
    with the discriminator (:data:`LOSS_NAMES`; docs/model.md, "Losses"). Each head's module gathers its targets
    and computes its terms (``detector``, ``depth_head``, ``smpl_head``, ``translation``, ``discriminator``);
    the model weights them with the config's ``losses``.

    During inference, ``model(images)`` or ``model(images, targets)`` (targets give only ``valid_box``; or pass
    ``valid_boxes``, ``FloatTensor[B, 4]``) returns a list of B dicts of K detections each, float32:

    - ``boxes`` (``FloatTensor[K, 4]``): xyxy, canvas pixels, not clipped; ``scores`` (``FloatTensor[K]``);
    - ``rotmat`` (``FloatTensor[K, 24, 3, 3]``), ``global_orient`` (``FloatTensor[K, 3]``), ``body_pose``
      (``FloatTensor[K, 69]``, axis-angle), ``betas`` (``FloatTensor[K, 10]``): the neutral adult body;
    - ``pelvis`` (``FloatTensor[K, 3]``, metres) in the canonical camera ``K_canonical`` (``FloatTensor[3, 3]``),
      ``rest_pelvis`` (``FloatTensor[K, 3]``, J0(betas)) and ``transl`` = ``pelvis`` - ``rest_pelvis``;
    - ``mask`` (``FloatTensor[K, S, S]``, S = 14 by default): mask confidences in [0, 1];
    - ``depth`` (``FloatTensor[H / 4, W / 4]``): the canonical body-surface depth map in metres.

    :meth:`predict` runs it on images of any size and returns persons in each image's true camera.

    Args:
        config: a model config dict, a YAML path or a name in ``pipelines/`` (``model_pmmd``, ``model_small``).
        backbone_weights: a local torchvision-layout ImageNet ResNet state dict to start from (never a download;
            wins over the config's ``backbone.weights``); :attr:`backbone_report` says what it loaded. The
            config's automatic backbone keys are resolved in :attr:`config` (``norm``, ``trainable_layers``).
        smpl_dir: the SMPL folder where the config's ``body_model`` names none that exists here
            (:class:`pmmd.model.bodies.ModelBodies`).
    """

    def __init__(self, config: dict | str | os.PathLike | None = None,
                 backbone_weights: str | os.PathLike | None = None, smpl_dir: str | os.PathLike | None = None) -> None:
        super().__init__()
        cfg = load_model_config(config)
        cfg["backbone"] = resolve_backbone_config(cfg["backbone"], backbone_weights)
        self.config = cfg
        ab = cfg["ablation"]
        self.f0 = float(cfg["canonical_focal"])
        self.weights = {k: float(v) for k, v in cfg["losses"].items()}
        if not ab["global_vertex_loss"]:
            self.weights["vert_global"] = 0.0
        self.normalize = Normalize()
        self.backbone, self.backbone_report = build_backbone(cfg["backbone"])  # WeightsReport | None
        c = self.backbone.out_channels
        self.rpn = build_rpn(cfg["rpn"], c)
        self.roi_heads = build_box_heads(cfg["box_head"], c)
        cp = cfg["cp_roi"]
        self.margin = float(cp["margin"])
        pool_kw = dict(output_size=int(cp["output_size"]), sampling_ratio=int(cp["sampling_ratio"]),
                       margin=self.margin, plain=not ab["cp_roi_align"])
        self.smpl_pooler = CPRoIPooler(("0", "1", "2", "3"), canonical_scale=float(cp["canonical_scale"]),
                                       canonical_level=int(cp["canonical_level"]), **pool_kw)
        sh = dict(cfg["smpl_head"])
        self.rois_per_image = int(sh.pop("rois_per_image"))
        self.smpl_head = SMPLHead(c, dense_attention=ab["dense_attention"], **sh)
        self.depth_head = DepthHead(c, **cfg["depth_head"])
        self.use_global = bool(ab["global_translation_feature"])
        self.trans_pooler = CPRoIPooler(("0",), **pool_kw)
        self.trans_head = TranslationHead(self.depth_head.out_channels, self.smpl_head.local_dim,
                                          use_global=self.use_global, use_local=ab["local_translation_feature"],
                                          **cfg["translation_head"])
        disc = cfg["discriminator"]
        self.discriminator = SMPLDiscriminator(**disc["args"]) if disc["enabled"] else None
        self.clip_boxes = bool(cfg["box_head"]["clip_boxes"])
        self.bodies = ModelBodies(cfg["body_model"], smpl_dir)  # plain attribute: not in the state dict

    # ------------------------------------------------------------------ shared parts
    def _valid_boxes(self, targets, b: int, h: int, w: int, device) -> torch.Tensor:
        if targets is None:
            return torch.tensor([[0.0, 0.0, w, h]], device=device).expand(b, 4)
        out = []
        for t in targets:
            if "valid_box" in t:
                out.append(t["valid_box"].to(device, torch.float32).reshape(4))
            elif "valid" in t:
                out.append(valid_boxes_from_masks(t["valid"][None].to(device))[0])
            else:
                out.append(torch.tensor([0.0, 0.0, w, h], device=device))
        return torch.stack(out)

    def _needs_depth(self) -> bool:
        return self.use_global or self.weights["depth"] > 0 or not self.training

    def _heads(self, feats, boxes: list[torch.Tensor], size: tuple[int, int], valid: torch.Tensor,
               merged: torch.Tensor | None) -> dict[str, torch.Tensor]:
        roi = self.smpl_pooler(feats, boxes, size, valid)
        out = self.smpl_head(roi)
        flat = torch.cat(boxes)
        g = self.trans_pooler({"0": merged}, boxes, size, valid) if self.use_global else None
        out["t_param"] = self.trans_head(g, out["local_feat"], flat, size, self.f0)
        out = {k: v.float() for k, v in out.items()}  # losses and decoding in float32 under AMP
        with torch.autocast(flat.device.type, enabled=False):
            out["pelvis"] = decode_translation(out["t_param"], flat.float(), size, self.f0, self.margin)
        return out

    def forward(self, images: torch.Tensor, targets: list[dict[str, Any]] | None = None,
                valid_boxes: torch.Tensor | None = None):
        x = self.normalize(images)
        b, _, h, w = x.shape
        feats = self.backbone(x)
        il = ImageList(x, [(h, w)] * b)
        valid = self._valid_boxes(targets, b, h, w, x.device) if valid_boxes is None else valid_boxes.to(x)
        depth = merged = None
        if self._needs_depth():
            depth, merged = self.depth_head(feats)
        if not self.training:
            return self._inference(il, feats, valid, depth, merged)
        if targets is None:
            raise ValueError("PMMD in training mode needs targets (call model.eval() to predict)")
        return self._weighted(self._losses(il, feats, targets, valid, depth, merged))

    # ------------------------------------------------------------------ training
    def _losses(self, il, feats, targets, valid, depth, merged) -> dict[str, torch.Tensor]:
        """Every unweighted term of non-zero weight, each computed by its head's module from its own targets."""
        dev = il.tensors.device
        size = il.image_sizes[0]
        det, keep = detection_targets(targets, dev)
        proposals, rpn = self.rpn(il, feats, det)
        cls, reg, pos, matched = box_losses(self.roi_heads, feats, proposals, il.image_sizes, det)
        terms = {"objectness": rpn["loss_objectness"], "rpn_box": rpn["loss_rpn_box_reg"], "classifier": cls,
                 "box_reg": reg}
        rois, person = sample_rois(pos, [k[m] for k, m in zip(keep, matched)], self.rois_per_image)
        if depth is not None and self.weights["depth"]:
            terms["depth"] = depth_head_loss(depth, targets, self.f0)
        if sum(len(r) for r in rois) == 0:
            zero = sum(p.sum() for p in self.parameters() if p.requires_grad) * 0.0
            return {**terms, **dict.fromkeys(PERSON_TERMS, zero)}
        pred = self._heads(feats, rois, size, valid, merged)
        gt = smpl_targets(targets, person, self.bodies, dev)
        gt.update(mask_targets(targets, person, rois, valid, self.smpl_pooler, dev))
        gt.update(translation_targets(targets, person, dev))
        body = predicted_bodies(self.bodies, pred["rotmat"], pred["betas"])
        terms.update(smpl_losses(pred, body, gt, size, self.f0, self.weights))
        terms.update(translation_losses(pred["pelvis"], body["vertices"], gt, self.weights))
        if self.discriminator is not None:
            terms.update(discriminator_losses(self.discriminator, pred, gt))
        return terms

    def _weighted(self, terms: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """``loss_<term>`` = weight x term for the terms of non-zero weight, in :data:`LOSS_NAMES` order."""
        out = {}
        for name in LOSS_NAMES:
            term = name.removeprefix("loss_")
            if term in terms and self.weights[term]:
                out[name] = self.weights[term] * terms[term]
        return out

    # ------------------------------------------------------------------ inference
    @torch.no_grad()
    def _inference(self, il, feats, valid, depth, merged) -> list[dict[str, torch.Tensor]]:
        h, w = il.image_sizes[0]
        proposals, _ = self.rpn(il, feats)
        dets = detect(self.roi_heads, feats, proposals, il.image_sizes, clip=self.clip_boxes)
        boxes = [d[0] for d in dets]
        n = [len(bx) for bx in boxes]
        K = torch.tensor([[self.f0, 0, w / 2], [0, self.f0, h / 2], [0, 0, 1.0]])
        if sum(n) == 0:
            return [self._empty(bx, s, K, depth, i) for i, (bx, s) in enumerate(dets)]
        pred = self._heads(feats, boxes, (h, w), valid, merged)
        rest = self.bodies.neutral(pred["betas"].device).rest_pelvis(pred["betas"])
        aa = torch.from_numpy(matrix_to_axis_angle(pred["rotmat"].double().cpu().numpy())).float()
        res = []
        for i, sl in enumerate(torch.arange(sum(n)).split(n)):
            sl = sl.to(pred["betas"].device)
            res.append({"boxes": boxes[i], "scores": dets[i][1], "rotmat": pred["rotmat"][sl],
                        "global_orient": aa[sl.cpu(), 0], "body_pose": aa[sl.cpu(), 1:].reshape(-1, 69),
                        "betas": pred["betas"][sl], "pelvis": pred["pelvis"][sl],
                        "transl": pred["pelvis"][sl] - rest[sl], "rest_pelvis": rest[sl],
                        "mask": torch.sigmoid(pred["mask_logits"][sl, 0]),
                        "K_canonical": K, "depth": depth[i, 0] if depth is not None else None})
        return res

    def _empty(self, boxes, scores, K, depth, i) -> dict[str, torch.Tensor]:
        s = self.smpl_pooler.output_size
        z = boxes.new_zeros
        return {"boxes": boxes, "scores": scores, "rotmat": z(0, 24, 3, 3), "global_orient": z(0, 3),
                "body_pose": z(0, 69), "betas": z(0, 10), "pelvis": z(0, 3), "transl": z(0, 3),
                "rest_pelvis": z(0, 3), "mask": z(0, s, s),
                "K_canonical": K, "depth": depth[i, 0] if depth is not None else None}

    def predict(self, images, K, *, vertices: bool = False, score_thresh: float | None = None):
        """Per image (HxWx3 uint8 RGB numpy, any size) and its 3x3 K: list of persons in the TRUE camera
        (pmmd.model.predict)."""
        from .predict import predict

        return predict(self, images, K, vertices=vertices, score_thresh=score_thresh)


def build_model(config: dict | str | os.PathLike | None = "model_pmmd",
                backbone_weights: str | os.PathLike | None = None, smpl_dir: str | os.PathLike | None = None) -> PMMD:
    """The PMMD model of a config (dict, YAML path, or a name in pipelines/: "model_pmmd", "model_small");
    ``smpl_dir``: see :class:`PMMD`."""
    return PMMD(config, backbone_weights, smpl_dir)


def count_parameters(module: nn.Module) -> int:
    return int(sum(p.numel() for p in module.parameters()))

