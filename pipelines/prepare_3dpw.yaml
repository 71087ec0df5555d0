# pmmd-prepare 3dpw: the documented defaults of the prepare step (datasets/3dpw.md).
# Use:  pmmd-prepare 3dpw --config pipelines/prepare_3dpw.yaml --root 3DPW --split test --smpl-dir SMPL --out OUT
# --split has no default on purpose (train, validation or test: say which). Options given on the command line
# override these. tests/converters/test_3dpw.py checks that they equal the CLI defaults.
converter: 3dpw
options:
  model: gendered              # ground-truth body model: each actor's gendered SMPL (official evaluation), or neutral
  validity: official           # official: write person-frames with campose_valid and non-zero poses2d (3dpw-eval);
                               # campose: drop only campose_valid = 0 (SPIN's test set); all: write all.
                               # is_valid always holds the official flag.
  frames_per_unit: 500         # frames per shard / work unit (a unit never spans two sequences)
  max_long_side: 1280          # stored resolution: 1080x1920 release images are stored at 720x1280, K and joints scaled
  jpeg_quality: 92
  workers: 1
