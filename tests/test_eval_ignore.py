"""Ignore regions in evaluation: the coverage rule of pmmd.evaluate.ignore (COCO's crowd rule: intersection over
the detection's area), box regions, unlabelled pixels."""

import numpy as np

from pmmd.evaluate.ignore import coverage, ignore_regions, on_ignore_region, unlabelled_coverage, unlabelled_mask
from pmmd.record import INSTANCE_UNLABELLED


# -- the coverage rule -------------------------------------------------------------------------------------------

def test_coverage_is_intersection_over_the_detection_area():
    det = np.array([[0, 0, 10, 10], [2, 2, 4, 4], [0, 0, 0, 10], [np.nan, 0, 10, 10]], float)
    cov = coverage(det, np.array([[5, 0, 20, 10]], float))
    np.testing.assert_allclose(cov[:, 0], [0.5, 0.0, 0.0, 0.0])  # half inside; outside; no area; not finite
    assert coverage(np.array([[6, 1, 8, 3]], float), np.array([[5, 0, 20, 10]], float))[0, 0] == 1.0
    assert coverage(det, np.zeros((0, 4))).shape == (4, 0)


def test_unlabelled_pixels_count_as_the_box_of_those_overlapping_the_detection():
    mask = np.zeros((50, 100), bool)
    mask[10:40, 20:30] = mask[10:40, 35:45] = True  # one body cut in two by an occluder at columns 30..34
    det = np.array([[20, 10, 45, 40], [0, 0, 22, 50], [60, 0, 90, 50], [-25, 10, 25, 40]], float)
    np.testing.assert_allclose(unlabelled_coverage(det, mask), [1.0, 2 * 30 / (22 * 50), 0.0, 5 / 25])
    assert on_ignore_region(det, np.zeros((0, 4)), mask, 0.5).tolist() == [True, False, False, False]
    assert on_ignore_region(det, np.zeros((0, 4)), mask, 0.2).tolist() == [True, False, False, True]


def test_regions_are_ignore_boxes_and_boxes_of_gt_persons_not_counted():
    rec = {"ignore_boxes": np.array([[1, 2, 3, 4]], np.float32),
           "bbox_body": np.array([[10, 10, 20, 20], [30, 30, 40, 40], [np.nan] * 4], np.float32)}
    np.testing.assert_array_equal(ignore_regions(rec, np.array([True, False, False])),
                                  [[1, 2, 3, 4], [30, 30, 40, 40]])
    assert ignore_regions({}, np.zeros(0, bool)).shape == (0, 4)


def test_unlabelled_mask_decodes_lazy_maps_only_where_the_image_has_such_pixels():
    calls = []

    def maps():
        calls.append(1)
        inst = np.zeros((4, 4), np.uint8)
        inst[1, 2] = INSTANCE_UNLABELLED
        return np.zeros((4, 4), np.float32), inst

    assert unlabelled_mask({"unlabelled_pixels": 0, "_maps": maps}) is None and not calls
    assert unlabelled_mask({"unlabelled_pixels": 1, "_maps": maps}).sum() == 1 and len(calls) == 1
    assert unlabelled_mask({"instance": np.zeros((4, 4), np.uint8)}) is None
    assert unlabelled_mask({}) is None
