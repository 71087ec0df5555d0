"""MS-COCO person keypoints with EFT / CLIFF pseudo-GT meshes (``pmmd-prepare coco``)."""
