"""Point labels from camera views: projection, bounds, occlusion, fusion, unlabelled points."""

from __future__ import annotations

import numpy as np
import pytest

from otas_logs.errors import ShapeError
from otas_logs.geometry.camera import CameraIntrinsics
from otas_logs.stages.point_labels import CameraView, PointLabelOptions, label_points, project_points

K = CameraIntrinsics(40, 30, 20.0, 20.0, 19.5, 14.5)


def _view(labels=None, confidence=0.5, depth=None, pose=None, camera="cam") -> CameraView:
    labels = np.ones((30, 40), np.uint8) if labels is None else labels
    conf = np.full((30, 40), confidence, np.float32) if np.isscalar(confidence) else confidence
    return CameraView(camera, 0, labels, conf, K, np.eye(4) if pose is None else pose, depth)


def _pixel_point(u: float, v: float, z: float) -> list[float]:
    """The camera-frame point that projects to pixel (u, v) at depth z (camera = world)."""
    return [(u - K.cx) / K.fx * z, (v - K.cy) / K.fy * z, z]


def test_a_point_takes_the_label_of_its_pixel():
    labels = np.zeros((30, 40), np.uint8)
    labels[10, 5], labels[20, 30] = 1, 2
    points = np.array([_pixel_point(5, 10, 4.0), _pixel_point(30, 20, 7.0), _pixel_point(12, 3, 5.0)])
    out = label_points(points, [_view(labels)])
    assert out.label.tolist() == [1, 2, 0]  # the third lands on background: seen, no class
    assert out.view.tolist() == [0, 0, 0]
    assert out.seen == 3 and out.labelled == 2


def test_points_behind_outside_or_too_near_are_unlabelled_without_a_score():
    points = np.array(
        [
            [0.0, 0.0, -3.0],  # behind the camera
            _pixel_point(45, 10, 5.0),  # right of the image
            _pixel_point(10, -2, 5.0),  # above it
            [0.0, 0.0, 0.1],  # nearer than min_depth_m
            _pixel_point(10, 10, 5.0),
        ]
    )
    out = label_points(points, [_view()])
    assert out.label.tolist() == [0, 0, 0, 0, 1]
    assert out.view.tolist() == [-1, -1, -1, -1, 0]
    assert np.isnan(out.score[:4]).all() and out.score[4] == pytest.approx(0.5)


def test_the_depth_image_hides_points_behind_a_nearer_surface():
    depth = np.full((30, 40), np.nan, np.float32)
    depth[10, 10] = 3.0  # a surface at 3 m in front of the first point
    depth[10, 20] = 8.0  # the second point lies on its surface
    points = np.array([_pixel_point(10, 10, 8.0), _pixel_point(20, 10, 8.0)])
    out = label_points(points, [_view(depth=depth)])
    assert out.view.tolist() == [-1, 0]


def test_without_depth_the_scan_itself_hides_points_behind_nearer_ones():
    # two points in one z-buffer cell, 2 m and 9 m away: the far one is behind the near one
    points = np.array([_pixel_point(10, 10, 2.0), _pixel_point(11, 10, 9.0), _pixel_point(30, 25, 9.0)])
    out = label_points(points, [_view()], PointLabelOptions(zbuffer_cell_px=4))
    assert out.view.tolist() == [0, -1, 0]


def test_depth_wins_over_the_scan_where_it_is_valid():
    # the camera measured 9 m at both pixels: the far point is what it saw (the near one, in
    # front of its depth, is not hidden either), though the scan alone would hide the far one
    depth = np.full((30, 40), 9.0, np.float32)
    points = np.array([_pixel_point(10, 10, 2.0), _pixel_point(11, 10, 9.0)])
    out = label_points(points, [_view(depth=depth)], PointLabelOptions(zbuffer_cell_px=4))
    assert out.view.tolist() == [0, 0]


def test_the_view_whose_best_class_scores_highest_decides():
    left = np.full((30, 40), 1, np.uint8)
    right = np.full((30, 40), 2, np.uint8)
    sure = np.full((30, 40), 0.3, np.float32)
    sure[:, 20:] = 0.9
    points = np.array([_pixel_point(5, 5, 5.0), _pixel_point(35, 5, 5.0)])
    out = label_points(points, [_view(left, 0.6, camera="a"), _view(right, sure, camera="b")])
    assert out.label.tolist() == [1, 2]
    assert out.view.tolist() == [0, 1]
    assert out.score.tolist() == pytest.approx([0.6, 0.9])


def test_views_are_placed_by_their_poses():
    # the camera 1 m along world x, looking along world x (optical z)
    pose = np.array([[0, 0, 1, 1.0], [-1, 0, 0, 0], [0, -1, 0, 0], [0, 0, 0, 1.0]])
    labels = np.zeros((30, 40), np.uint8)
    labels[14:16, 19:21] = 3  # the image centre
    out = label_points(np.array([[6.0, 0.0, 0.0], [-4.0, 0.0, 0.0]]), [_view(labels, pose=pose)])
    assert out.label.tolist() == [3, 0] and out.view.tolist() == [0, -1]


def test_distorted_cameras_project_through_their_model():
    import cv2

    k = CameraIntrinsics(40, 30, 20.0, 20.0, 19.5, 14.5, "plumb_bob", (-0.2, 0.05, 0.001, 0.002, 0.0))
    points = np.array([[0.5, -0.3, 2.0], [-0.8, 0.4, 3.0]])
    expected, _ = cv2.projectPoints(
        points.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), k.k, np.array(k.distortion)
    )
    np.testing.assert_allclose(project_points(points, k), expected.reshape(-1, 2), atol=1e-9)
    plain = project_points(points, K)
    np.testing.assert_allclose(plain[:, 0], K.fx * points[:, 0] / points[:, 2] + K.cx)


def test_views_of_the_wrong_shape_are_refused():
    bad = CameraView("cam", 0, np.zeros((10, 10), np.uint8), np.zeros((30, 40), np.float32), K, np.eye(4))
    with pytest.raises(ShapeError, match="labels"):
        label_points(np.zeros((1, 3)), [bad])
    with pytest.raises(ShapeError, match="points_world_m"):
        label_points(np.zeros((4, 2)), [_view()])


def test_no_view_leaves_every_point_unlabelled():
    out = label_points(np.ones((5, 3)), [])
    assert out.label.tolist() == [0] * 5 and out.seen == 0 and np.isnan(out.score).all()
