# Step-1 (single-person crops) augmentation: pmmd.data.Step1CropDataset, one item per person.
step: 1
seed: 0
canonical_focal: 1000.0    # f0 of the canonical-focal targets, principal point at the crop centre
pad_value: [0, 0, 0]
maps: render              # depth/instance: "render" re-renders the labelled bodies (exact), "warp" resamples the stored maps
                          # "deferred": render's maps, drawn by the trainer on its device (docs/training.md)
renderer: zbuffer         # re-render / truncation: "zbuffer" (exact z-buffer, default) or "raycast" (open3d)
truncation_samples: 64
drop_outside: true
min_visible_pixels: 0
min_box_pixels: 8.0        # persons whose whole-body box is smaller (max side, stored pixels) get no crop
ops:
  - type: HorizontalFlip
    p: 0.5
  - type: InPlaneRotation
    p: 0.0
    max_deg: 30.0
  - type: SquareCrop       # centre-padded square around the whole-body box, aspect ratio kept
    size: 256
    context: 1.2           # side = context x max(box width, box height)
    scale: [1.0, 1.0]      # random factor on the side (no jitter by default)
    shift: 0.0             # random centre shift, share of the side (at most half the box: stays on the person)
  - type: ColorJitter
    p: 0.8
    brightness: 0.2
    contrast: 0.2
    saturation: 0.2
    hue: 0.02
  - type: SyntheticOcclusion
    p: 0.0
    max_count: 2
    size: [0.1, 0.3]
