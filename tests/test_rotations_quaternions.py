"""Rotation helpers against scipy's Rotation (an independent implementation)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

from imucal.kinematics import rotations as rot

finite = st.floats(-3.0, 3.0, allow_nan=False)
vec3 = arrays(np.float64, (3,), elements=finite)


def _scipy_quat_wxyz(r: Rotation) -> np.ndarray:
    xyzw = r.as_quat()
    return np.concatenate((xyzw[..., 3:], xyzw[..., :3]), axis=-1)


def _canon(q: np.ndarray) -> np.ndarray:
    return q * np.where(q[..., :1] < 0, -1.0, 1.0)


def test_exp_matches_scipy_rotvec() -> None:
    rng = np.random.default_rng(1)
    rv = rng.normal(size=(200, 3)) * 1.5
    ours = rot.quat_exp(rv)
    ref = _scipy_quat_wxyz(Rotation.from_rotvec(rv))
    np.testing.assert_allclose(_canon(ours), _canon(ref), atol=1e-12)
    np.testing.assert_allclose(
        rot.quat_to_matrix(ours), Rotation.from_rotvec(rv).as_matrix(), atol=1e-12
    )


def test_product_matches_scipy_composition() -> None:
    rng = np.random.default_rng(2)
    a = Rotation.random(50, random_state=3)
    b = Rotation.random(50, random_state=4)
    ours = rot.quat_multiply(_scipy_quat_wxyz(a), _scipy_quat_wxyz(b))
    np.testing.assert_allclose(_canon(ours), _canon(_scipy_quat_wxyz(a * b)), atol=1e-12)
    v = rng.normal(size=(50, 3))
    np.testing.assert_allclose(rot.quat_rotate(_scipy_quat_wxyz(a), v), a.apply(v), atol=1e-12)


@given(vec3)
@settings(max_examples=100, deadline=None)
def test_log_inverts_exp(rv: np.ndarray) -> None:
    angle = np.linalg.norm(rv)
    if angle > np.pi:  # log returns the equivalent vector of norm <= pi
        rv = rv * (1 - 2 * np.pi / angle) if angle < 2 * np.pi else rv * 0.1
    np.testing.assert_allclose(rot.quat_log(rot.quat_exp(rv)), rv, atol=1e-9)


def test_matrix_roundtrip_all_pivots() -> None:
    rots = Rotation.random(500, random_state=5)
    # include rotations by pi about each axis (the non-trace pivots)
    extra = Rotation.from_rotvec(np.pi * np.eye(3))
    mats = np.concatenate((rots.as_matrix(), extra.as_matrix()))
    q = rot.matrix_to_quat(mats)
    np.testing.assert_allclose(rot.quat_to_matrix(q), mats, atol=1e-12)
    np.testing.assert_allclose(rot.matrix_to_rotvec(rots.as_matrix()), rots.as_rotvec(), atol=1e-10)


def test_skew_is_cross_product() -> None:
    rng = np.random.default_rng(6)
    a = rng.normal(size=(10, 3))
    b = rng.normal(size=(10, 3))
    np.testing.assert_allclose(np.einsum("kij,kj->ki", rot.skew(a), b), np.cross(a, b))


def test_local_perturbation_convention() -> None:
    """matrix(q ⊗ exp(d)) = matrix(q) (I + skew(d)) to first order (paper eq. 10)."""
    q = _scipy_quat_wxyz(Rotation.random(random_state=7))
    d = np.array([1e-6, -2e-6, 3e-6])
    lhs = rot.quat_to_matrix(rot.quat_multiply(q, rot.quat_exp(d)))
    rhs = rot.quat_to_matrix(q) @ (np.eye(3) + rot.skew(d))
    np.testing.assert_allclose(lhs, rhs, atol=1e-11)


def test_right_jacobian_first_order() -> None:
    rng = np.random.default_rng(8)
    for theta in [np.zeros(3), rng.normal(size=3), np.array([1e-7, 0, 0])]:
        d = rng.normal(size=3) * 1e-6
        lhs = rot.quat_to_matrix(rot.quat_exp(theta + d))
        rhs = rot.quat_to_matrix(
            rot.quat_multiply(rot.quat_exp(theta), rot.quat_exp(rot.right_jacobian(theta) @ d))
        )
        np.testing.assert_allclose(lhs, rhs, atol=1e-11)


@given(vec3, vec3)
@settings(max_examples=100, deadline=None)
def test_two_vectors(a: np.ndarray, b: np.ndarray) -> None:
    if np.linalg.norm(a) < 1e-3 or np.linalg.norm(b) < 1e-3:
        return
    q = rot.quat_from_two_vectors(a, b)
    np.testing.assert_allclose(
        rot.quat_rotate(q, a / np.linalg.norm(a)), b / np.linalg.norm(b), atol=1e-9
    )


def test_two_vectors_opposite_and_batched() -> None:
    a = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0]])
    b = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
    q = rot.quat_from_two_vectors(a, b)
    np.testing.assert_allclose(rot.quat_rotate(q, a), b, atol=1e-12)
    np.testing.assert_allclose(rot.rotation_angle(q), [np.pi, 0.0], atol=1e-12)
