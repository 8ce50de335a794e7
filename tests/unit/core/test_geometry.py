import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from harvestbot.core.geometry import (
    RigidTransform,
    Vec3,
    quaternion_wxyz_from_rotation,
    rotation_from_quaternion_wxyz,
    rotation_from_rpy,
    rpy_from_rotation,
)

angles = st.floats(-math.pi, math.pi, allow_nan=False)
coords = st.floats(-5000, 5000, allow_nan=False)


@st.composite
def transforms(draw):
    t = [draw(coords) for _ in range(3)]
    return RigidTransform.from_rpy(t, draw(angles), draw(st.floats(-1.5, 1.5)), draw(angles))


@st.composite
def points(draw):
    return np.array([draw(coords) for _ in range(3)])


@given(transforms())
def test_inverse_round_trips_to_identity(t):
    assert (t @ t.inverse()).almost_equal(RigidTransform.identity(), atol=1e-6)
    assert (t.inverse() @ t).almost_equal(RigidTransform.identity(), atol=1e-6)


@given(transforms(), points())
def test_apply_then_inverse_returns_the_point(t, p):
    np.testing.assert_allclose(t.inverse().apply(t.apply(p)), p, atol=1e-6)


@given(transforms(), transforms(), points())
def test_composition_is_applying_in_sequence(a, b, p):
    np.testing.assert_allclose((a @ b).apply(p), a.apply(b.apply(p)), atol=1e-6)


@given(transforms(), transforms(), transforms())
def test_composition_is_associative(a, b, c):
    assert ((a @ b) @ c).almost_equal(a @ (b @ c), atol=1e-6)


@given(transforms(), points(), points())
def test_rigid_transforms_keep_distances(t, p, q):
    assert math.isclose(
        np.linalg.norm(t.apply(p) - t.apply(q)), np.linalg.norm(p - q), rel_tol=1e-9, abs_tol=1e-6
    )


@given(angles, st.floats(-1.5, 1.5), angles)
def test_rpy_round_trips(roll, pitch, yaw):
    r = rotation_from_rpy(roll, pitch, yaw)
    np.testing.assert_allclose(rotation_from_rpy(*rpy_from_rotation(r)), r, atol=1e-9)


@given(transforms())
def test_quaternion_round_trips(t):
    q = quaternion_wxyz_from_rotation(t.rotation)
    assert math.isclose(sum(v * v for v in q), 1.0, rel_tol=1e-9)
    np.testing.assert_allclose(rotation_from_quaternion_wxyz(*q), t.rotation, atol=1e-9)


def test_matrix_round_trip_and_batch_apply():
    t = RigidTransform.from_rpy([1, 2, 3], 0.1, 0.2, 0.3)
    assert RigidTransform.from_matrix(t.as_matrix()).almost_equal(t)
    pts = np.arange(12.0).reshape(4, 3)
    np.testing.assert_allclose(t.apply(pts)[2], t.apply(pts[2]))


def test_rejects_non_rotations_and_is_immutable():
    with pytest.raises(ValueError, match="orthonormal"):
        RigidTransform(np.diag([1.0, 1.0, -1.0]), np.zeros(3))
    with pytest.raises(ValueError, match="last row"):
        RigidTransform.from_matrix(np.ones((4, 4)))
    t = RigidTransform.identity()
    with pytest.raises(ValueError, match="read-only"):
        t.translation[0] = 5.0


def test_vec3_arithmetic():
    a, b = Vec3(1, 2, 3), Vec3(4, 6, 3)
    assert a + b == Vec3(5, 8, 6)
    assert b - a == Vec3(3, 4, 0)
    assert (b - a).norm() == 5.0
    assert 2 * a == Vec3(2, 4, 6)
    assert a.with_z(0) == Vec3(1, 2, 0)
    assert Vec3.from_array(a.to_array()) == a
