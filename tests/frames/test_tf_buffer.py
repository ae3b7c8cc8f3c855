from __future__ import annotations

import numpy as np
import pytest

from otas_logs.frames.tf_buffer import TfBuffer, TfCycleError, TfLookupError
from otas_logs.geometry.series import ExtrapolationError
from otas_logs.geometry.transforms import RigidTransform, quat_from_rpy


def _tf(x: float, yaw: float = 0.0) -> RigidTransform:
    return RigidTransform((x, 0.0, 0.0), tuple(quat_from_rpy(0.0, 0.0, yaw)))


@pytest.fixture
def buffer() -> TfBuffer:
    tf = TfBuffer()
    tf.add("map", "odom", 0, _tf(10.0), static=True)
    tf.add("odom", "base", 100, _tf(0.0), static=False)
    tf.add("odom", "base", 200, _tf(2.0, 0.2), static=False)
    tf.add("base", "camera", 0, _tf(0.5), static=True)
    tf.add("/base", "/lidar", 0, _tf(-0.5), static=True)  # tf2 ignores leading slashes
    return tf


def test_chain_through_static_and_dynamic_edges(buffer):
    expected = _tf(10.0).compose(_tf(1.0, 0.1)).compose(_tf(0.5))
    np.testing.assert_allclose(buffer.lookup("map", "camera", 150).matrix(), expected.matrix(), atol=1e-12)


def test_lookup_between_siblings_and_backwards(buffer):
    np.testing.assert_allclose(
        buffer.lookup("camera", "lidar", 120).translation_m, (-1.0, 0.0, 0.0), atol=1e-12
    )
    forward = buffer.lookup("map", "camera", 180).matrix()
    np.testing.assert_allclose(
        buffer.lookup("camera", "map", 180).matrix(), np.linalg.inv(forward), atol=1e-12
    )


def test_no_extrapolation_beyond_tolerance(buffer):
    with pytest.raises(ExtrapolationError, match="odom -> base"):
        buffer.lookup("map", "camera", 250)
    assert not buffer.can_lookup("map", "camera", 50)
    lenient = TfBuffer(tolerance_ns=60)
    lenient.add("odom", "base", 100, _tf(0.0), static=False)
    assert lenient.lookup("odom", "base", 150).translation_m == (0.0, 0.0, 0.0)


def test_unknown_frames_and_disconnected_trees_name_the_frames(buffer):
    with pytest.raises(TfLookupError, match="'nowhere' is not in the TF tree"):
        buffer.lookup("map", "nowhere", 150)
    buffer.add("world", "gps", 0, _tf(1.0), static=True)
    with pytest.raises(TfLookupError, match=r"no TF path between 'gps' and 'camera'.*'world' and 'map'"):
        buffer.lookup("gps", "camera", 150)


def test_covers_and_prune(buffer):
    assert buffer.covers("map", "camera", 200) and not buffer.covers("map", "camera", 201)
    assert buffer.covers("base", "camera", 10_000)  # static only
    for t in range(300, 1000, 100):
        buffer.add("odom", "base", t, _tf(t / 100), static=False)
    buffer.prune(650)
    assert buffer.lookup("odom", "base", 650).translation_m[0] == pytest.approx(6.5)
    assert not buffer.can_lookup("odom", "base", 400)


def test_a_transform_closing_a_loop_is_refused_naming_the_frames(buffer):
    """Before: the chain walk went round the loop and every lookup through it was the identity."""
    with pytest.raises(TfCycleError, match=r"TF cycle: odom -> base -> camera -> odom"):
        buffer.add("camera", "odom", 0, _tf(1.0), static=True)
    with pytest.raises(TfCycleError, match=r"TF cycle: base -> base"):
        buffer.add("base", "base", 300, _tf(1.0), static=False)
    buffer.add("map", "base", 300, _tf(1.0), static=False)  # reparenting without a loop is fine
    assert buffer.root("camera") == "map"


def test_dynamic_edges_are_bounded_by_count_whatever_the_stamps():
    tf = TfBuffer(max_samples=5)
    dropped = [tf.add("odom", "base", 1000 + t, _tf(t), static=False) for t in range(8)]
    assert dropped == [0] * 5 + [1] * 3
    assert not tf.can_lookup("odom", "base", 1002) and tf.lookup("odom", "base", 1007).translation_m[0] == 7.0
