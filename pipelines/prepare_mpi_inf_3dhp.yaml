# pmmd-prepare mpi-inf-3dhp: the documented defaults of the prepare step (datasets/mpi-inf-3dhp.md).
# Use:  pmmd-prepare mpi-inf-3dhp --config pipelines/prepare_mpi_inf_3dhp.yaml --root 3DHP --split train --out OUT
# --split has no default on purpose (train or test). Options given on the command line override these.
# tests/converters/test_mpi_inf_3dhp.py checks that they equal the CLI defaults.
converter: mpi-inf-3dhp
options:
  select: auto                 # train frames: every frame_step-th, or exactly the frames SPIN's fits name (auto)
  outside_joints: auto         # skip train frames with a joint outside the image, keep test frames
  max_fit_error: 0.1           # metres: reject a SPIN fit farther than this from annot3 after the transl solve
  test_joints3d: univ_annot3   # what the official test evaluation uses
  test_frames: valid           # valid_frame = 1 only (2,929 frames)
  test_intrinsics: fitted      # K fitted per test sequence to its own annot3 -> annot2
  box_margin: 0.1              # joint box growth per side for persons without a mesh
  frames_per_unit: 500
  max_long_side: 1280
  jpeg_quality: 92             # the size / PSNR knee (docs/shard-format.md, "JPEG quality")
  workers: 1
