# The PMMD model (pmmd.model.build_model("model_pmmd")) and the schema of every model config: each key the model
# reads is here with its default and its source. A config (a dict, a YAML file or model_small.yaml) is merged over
# this file (or over its `base:`, a config name or path), key by key; a key not named here is an error.
# "paper" = PMMD section 3/4; "CRMH" = JiangWenPL/multiperson configs/smpl/tune.py + smpl_head.py + smpl_loss.py;
# "tv" = torchvision 0.29 Faster / Mask R-CNN defaults; "pmmd" = our choice where both are silent (docs/model.md).
canonical_focal: 1000.0        # f0 (px) of the canonical camera, principal point at the canvas centre (paper, CRMH);
                               # pmmd-train sets it from the recipe's canvas (1000 x min(H/512, W/832))
body_model:                    # predicted body: neutral adult (10 betas); GT bodies: record's gender + kid template
  standin: false               # true: pmmd's stand-in model (tests); false: SMPL from smpl_dir or PMMD_SMPL_DIR
  smpl_dir: null               # SMPL folder; null (or a folder missing here): the command's --smpl-dir
backbone:
  name: resnet50               # paper / CRMH: ResNet-50 + FPN (resnet18, resnet34, resnet101 also)
  norm: auto                   # auto: frozen_batchnorm with weights (tv detection), batchnorm without (tv with
                               # weights=None); groupnorm for tiny per-GPU batches
  fpn_channels: 256            # tv / CRMH
  weights: null                # a local torchvision-layout ImageNet ResNet state dict (pmmd-train --backbone-weights)
  trainable_layers: null       # stages trained from the top (layer4 .. conv1); null: 3 with weights (tv: stem and
                               # layer1 frozen = mmdetection's frozen_stages=1), 5 (all) without
rpn:                           # tv = mmdet-1x (CRMH): 256 anchors, IoU 0.7 / 0.3
  anchor_sizes: [32, 64, 128, 256, 512]   # tv: one size per FPN level P2-P6 (px)
  aspect_ratios: [0.5, 1.0, 2.0]          # tv: h / w of the anchors at every level
  fg_iou: 0.7                  # an anchor with IoU >= this with a GT box is a positive
  bg_iou: 0.3                  # an anchor with IoU < this with every GT box is a negative
  batch_size_per_image: 256    # anchors sampled per image for the RPN losses
  positive_fraction: 0.5       # share of positives among them (at most)
  pre_nms_top_n_train: 2000    # tv: proposals per level kept before NMS, training
  post_nms_top_n_train: 2000   # tv: proposals per image kept after NMS, training
  pre_nms_top_n_test: 1000     # tv: the same in evaluation mode
  post_nms_top_n_test: 1000
  nms_thresh: 0.7              # tv: IoU of the proposals' NMS
  score_thresh: 0.0            # tv: proposals below this objectness are dropped
  ignore_iof: 0.5              # mmdet ignore_iof_thr: an anchor with IoF > this in an ignore region is no negative
box_head:                      # tv / CRMH: 7x7 RoI-Align sr 2, two FC 1024, 2 classes (person, background)
  pool_size: 7                 # RoI-Align output side (bins)
  sampling_ratio: 2            # RoI-Align samples per bin side
  representation: 1024         # width of the two FC layers
  fg_iou: 0.5                  # CRMH rcnn: 512 RoIs, 25 % positives, IoU 0.5
  bg_iou: 0.5
  batch_size_per_image: 512
  positive_fraction: 0.25
  score_thresh: 0.05           # CRMH test_cfg.rcnn
  nms_thresh: 0.5              # CRMH test_cfg.rcnn
  detections_per_img: 100      # CRMH test_cfg.rcnn
  clip_boxes: false            # pmmd: whole-body boxes of truncated people leave the canvas; keep them unclipped
  ignore_iof: 0.5              # mmdet ignore_iof_thr: a proposal with IoF > this in an ignore region is no negative
cp_roi:                        # Center-Padding RoI-Align for the SMPL and translation branches (paper 3.1)
  output_size: 14              # CRMH SMPL RoI 14x14
  sampling_ratio: 2            # CRMH / tv
  margin: 0.0                  # pmmd: square side = max(w, h) (1 + margin) of the whole-body box
  canonical_scale: 224         # tv LevelMapper
  canonical_level: 4
smpl_head:                     # CRMH SMPLHead + the paper's dense-attention mask branch
  rois_per_image: 64           # pmmd: positive RoIs per image that train the SMPL branch (random subset; 0: all)
  mask_channels: 256           # pmmd (Mask R-CNN-like mask convs)
  mask_convs: 2
  conv_channels: 256           # CRMH: 4 x conv3x3 256 + BN + ReLU, last stride 2, avg-pool
  hidden: 1024                 # CRMH IEF fc1 / fc2
  iterations: 3                # CRMH IEF iterations (paper: "as CRMH")
  local_dim: 3                 # pmmd: local translation features regressed by IEF (CRMH's camera has 3)
  dropout: 0.5                 # CRMH / HMR
  num_betas: 10                # paper
depth_head:                    # global depth head on P2-P5, semantic-FPN merge (docs/model.md, "Global depth head")
  channels: 128                # merged-map channels (also the translation head's global features)
  groups: 32                   # GroupNorm groups
  init_depth: 8.0              # initial canonical depth (m) everywhere
translation_head:              # pmmd: CP-RoI of the depth head's features + local features + RoI geometry
  channels: 128                # convs on the pooled depth-head features
  hidden: 256                  # width of the MLP
  init_depth: 0.6              # initial log(Z side / f0) ~ log(1.8 m), a standing adult in a whole-body RoI
ablation:                      # paper Table 4: every switch true is the full model
  cp_roi_align: true           # false: plain torchvision RoI-Align on the raw box
  dense_attention: true        # false: the mask confidence is not concatenated onto the RoI features
  global_vertex_loss: true     # false: loss_vert_global weight forced to 0
  global_translation_feature: true   # false: the translation head does not see the depth head's features
  local_translation_feature: true    # false: the translation head does not see the SMPL head's local features
losses:                        # weights of the loss_<key> terms; 0 disables a term (it is then not computed nor returned)
  objectness: 1.0              # tv / mmdet default
  rpn_box: 1.0
  classifier: 1.0
  box_reg: 1.0
  depth: 1.0                   # pmmd: paper's lambda_Ddepth not given
  betas: 0.01                  # CRMH
  pose: 1.0                    # CRMH (MSE on rotation matrices)
  j3d: 1.0                     # CRMH (x1)
  j2d: 4.0                     # CRMH (x4, box-normalised, confidence-weighted)
  mask: 1.0                    # pmmd: paper's lambda_2DMask not given; Mask R-CNN's 1
  trans: 1.0                   # pmmd: paper's lambda_Trans not given
  vert_local: 1.0              # CRMH vertex loss x1
  vert_global: 1.0             # pmmd: paper's lambda_glo not given
  adv: 0.0166667               # CRMH re_weight 1/60 (only with discriminator.enabled)
  disc: 0.0166667
discriminator:                 # HMR / CRMH pose + shape discriminator; off by default (paper does not use it)
  enabled: false
  args:                        # pmmd.model.discriminator.SMPLDiscriminator's arguments
    num_betas: 10              # betas the shape critic reads
    embed: 32                  # per-joint rotation embedding width
    hidden: 1024               # full-pose critic width
predict:                       # PMMD.predict / pmmd-predict
  canvas: [512, 832]           # CRMH / paper Step-2 canvas (H, W): images are letterboxed into it; pmmd-train
                               # writes the recipe's training canvas here
  score_thresh: 0.5            # CRMH demo.py
