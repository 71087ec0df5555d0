# Step-2 (multi-person, full image) augmentation: pmmd.augment.Pipeline / pmmd.data.Step2Dataset.
# Every default is written down; see docs/augmentation.md for what each op does exactly.
step: 2
seed: 0                    # base seed; a sample's generator is a function of (seed, epoch, index)
canonical_focal: 1000.0    # f0 of the canonical-focal targets (pelvis_canonical, transl_canonical)
pad_value: [0, 0, 0]       # RGB of padded image area (depth 0, instance 0 there)
maps: render              # depth/instance: "render" re-renders the labelled bodies (exact), "warp" resamples the stored maps
                          # "deferred": render's maps, drawn by the trainer on its device (docs/training.md)
renderer: zbuffer         # re-render / truncation: "zbuffer" (exact z-buffer, default) or "raycast" (open3d)
truncation_samples: 64     # rays per side of the grid estimating truncation of bodies cut by the canvas
drop_outside: true         # drop persons whose whole-body box ends fully outside the canvas
min_visible_pixels: 0      # also drop persons with fewer visible pixels (0: keep fully occluded ones)
ops:
  - type: HorizontalFlip
    p: 0.5
  - type: InPlaneRotation  # camera roll about the principal point (needs fx = fy); off by default
    p: 0.0
    max_deg: 15.0
  - type: RotatePortrait   # portrait images (H > W) turned 90 degrees onto the landscape canvas, exactly; off:
    p: 0.0                 # the paper fits every image upright (a 1080x1920 frame then fills ~35 % of the canvas)
    direction: random      # cw, ccw or random
  - type: Padding3D        # the paper's global 3D padding; without it: fit to the canvas and centre
    size: [512, 832]       # training canvas H x W (the paper's Step-2)
    p: 0.5                 # probability of a random scale + shift (paper)
    scale: [0.8, 1.2]      # scale relative to fitting the image to the canvas
    margin: 0.0            # pixels every kept body stays inside the canvas
    keep: box              # "box": whole-body boxes inside the image stay inside; "pelvis": projected pelvis
    depth_range: [1.0, 40.0]  # canonical-focal pelvis depth (m) every kept body must keep
    min_image_overlap: 0.5 # the image covers at least this share of the canvas along each axis (if possible)
  - type: ColorJitter
    p: 0.8
    brightness: 0.2
    contrast: 0.2
    saturation: 0.2
    hue: 0.02
  - type: SyntheticOcclusion
    p: 0.0                 # off by default
    max_count: 3
    size: [0.05, 0.2]      # rectangle sides as a share of the image's short side
