# pmmd-prepare agora: the documented defaults of the prepare step (datasets/agora.md).
# Use:  pmmd-prepare agora --config pipelines/prepare_agora.yaml --root AGORA --smpl-dir SMPL --out OUT
# Options given on the command line override these. tests/converters/test_agora.py checks that they equal the CLI defaults.
converter: agora
options:
  split: train
  image_res: 1280x720          # which release images to read: 1280x720 (…_1280x720.png) or 3840x2160
  max_long_side: 1280          # stored resolution: long side capped (4K input is downscaled, K and joints scaled)
  jpeg_quality: 92             # the size / PSNR knee (docs/shard-format.md, "JPEG quality")
  images_per_unit: 64          # images per shard / work unit
  reproj_threshold: 2.0        # self-check: max joint distance to gt_joints_2d, pixels at 1280x720 (scaled)
  require_valid: true          # reject persons with isValid False (official evaluation keeps isValid persons)
  min_occlusion: 0.0           # dataframe occlusion range kept, percent (official evaluation: 0-90)
  max_occlusion: 90.0
  min_joints_in_image: 8       # of the first count_joints projected joints (official training processing: 8 of 25)
  count_joints: 25
  workers: 1
