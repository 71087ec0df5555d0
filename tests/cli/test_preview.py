"""pmmd-augment preview: one colour per person in every panel, maps for every view, no empty top view."""

from __future__ import annotations

import argparse

import cv2
import numpy as np

from pmmd.cli import augment as A



def test_person_colour_is_shared_by_box_and_instance_panels(ds, bodies):
    rec = ds[3]
    img = A.annotated(rec, bodies, bodies.faces(), overlay="off")
    inst = A.instance_colour(rec["instance"], rec["person_id"])
    for k, b in enumerate(rec["bbox_body"]):
        x0, y0 = (int(round(v)) for v in b[:2])
        if 0 <= x0 < img.shape[1] - 2 and 0 <= y0 < img.shape[0] - 2:
            box_px = img[y0 + 1, x0 + 1]
            ys, xs = np.nonzero(rec["instance"] == k + 1)
            if len(ys):
                assert np.array_equal(box_px, inst[ys[0], xs[0]]), k
                assert np.array_equal(box_px, A.person_colours(rec["person_id"])[k])


def test_preview_has_maps_for_every_view_and_a_sensible_width(shards, tmp_path):
    args = argparse.Namespace(shards=[str(shards)], n=1, k=3, seed=0, out=str(tmp_path / "p.png"), crops=False,
                              config=None, as_configured=False, smpl_dir=None, maps="all", overlay="outline")
    img = cv2.imread(str(A.preview(args)))
    assert img.shape[1] < 2200 and img.shape[0] > 3 * A.TILE_H  # 3 rows per sample (views, depth, instance)


def test_top_view_of_no_persons_is_a_message():
    empty = {"pelvis_canonical": np.zeros((0, 3)), "person_id": np.zeros(0, np.int32)}
    tile = A.top_view(empty, [dict(empty)])
    assert tile.shape == (A.TILE_H, A.TILE_H, 3) and (tile < 100).any()
