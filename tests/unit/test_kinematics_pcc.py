"""The segment transform (paper Eq. 1) against closed forms."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kinematics.pcc import rot_y, rot_z, segment_centreline, segment_transform

angles = st.floats(-np.pi * 0.99, np.pi * 0.99, allow_nan=False)
lengths = st.floats(1.0, 200.0)


def eq1_literal(theta: float, phi: float, length: float) -> np.ndarray:
    """Eq. 1 multiplied out as written, with r = L/θ (θ ≠ 0 only)."""
    r = length / theta
    p = np.array([r * (1 - np.cos(theta)), 0.0, r * np.sin(theta)])

    def h(rot=None, trans=None):
        m = np.eye(4)
        if rot is not None:
            m[:3, :3] = rot
        if trans is not None:
            m[:3, 3] = trans
        return m

    return h(rot_z(phi)) @ h(trans=p) @ h(rot_y(theta)) @ h(rot_z(-phi))


@given(angles.filter(lambda t: abs(t) > 1e-3), angles, lengths)
def test_matches_the_literal_product(theta, phi, length):
    np.testing.assert_allclose(
        segment_transform(theta, phi, length), eq1_literal(theta, phi, length), atol=1e-9
    )


def test_straight_segment_is_exact():
    t = segment_transform(0.0, 0.7, 80.0)
    expected = np.eye(4)
    expected[2, 3] = 80.0
    assert np.array_equal(t, expected)


@pytest.mark.parametrize("theta", [1e-4, 1e-6, 1e-9, 1e-12, -1e-8])
def test_smooth_through_zero(theta):
    # Against the series r(1-cos θ) = Lθ/2 - Lθ³/24 and r sin θ = L - Lθ²/6, which are exact to
    # far below double precision at these angles.
    length = 70.0
    t = segment_transform(theta, 0.0, length)
    assert t[0, 3] == pytest.approx(length * theta / 2 - length * theta**3 / 24, rel=1e-12, abs=1e-300)
    assert t[2, 3] == pytest.approx(length - length * theta**2 / 6, rel=1e-15)


@given(angles, angles, lengths)
def test_rotation_is_orthonormal(theta, phi, length):
    r = segment_transform(theta, phi, length)[:3, :3]
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0, abs=1e-12)


@given(angles, angles, lengths)
def test_tip_tangent_is_the_bent_axis(theta, phi, length):
    """The tip's z axis is the arc's tangent: turned by θ in the plane at angle φ."""
    r = segment_transform(theta, phi, length)[:3, :3]
    expected = [np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)]
    np.testing.assert_allclose(r[:, 2], expected, atol=1e-12)


@settings(max_examples=30)
@given(angles, angles, lengths)
def test_arc_length_is_preserved(theta, phi, length):
    pts = segment_centreline(theta, phi, length, 4001)
    arc = np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1))
    assert arc == pytest.approx(length, rel=1e-6)
    # Every point lies on the circle of radius L/θ in the bending plane (a constant curvature).
    if abs(theta) > 1e-2:
        r = length / theta
        centre = np.array([r * np.cos(phi), r * np.sin(phi), 0.0])
        np.testing.assert_allclose(np.linalg.norm(pts - centre, axis=1), abs(r), rtol=1e-9)


@given(angles, angles, lengths, st.floats(0.05, 0.95))
def test_composition_of_two_halves(theta, phi, length, split):
    """Two pieces of one arc, same curvature and plane, compose to the whole arc."""
    a = segment_transform(theta * split, phi, length * split)
    b = segment_transform(theta * (1 - split), phi, length * (1 - split))
    np.testing.assert_allclose(a @ b, segment_transform(theta, phi, length), atol=1e-9)


def test_vectorised_matches_scalar():
    rng = np.random.default_rng(0)
    theta = rng.uniform(-2, 2, (5, 7))
    phi = rng.uniform(-1, 1, (5, 7))
    out = segment_transform(theta, phi, 60.0)
    assert out.shape == (5, 7, 4, 4)
    for idx in np.ndindex(5, 7):
        np.testing.assert_array_equal(out[idx], segment_transform(theta[idx], phi[idx], 60.0))


def test_centreline_runs_from_base_to_tip():
    pts = segment_centreline(1.2, 0.3, 70.0, 16)
    assert pts.shape == (16, 3)
    np.testing.assert_array_equal(pts[0], 0.0)
    np.testing.assert_allclose(pts[-1], segment_transform(1.2, 0.3, 70.0)[:3, 3], atol=1e-12)
    with pytest.raises(ValueError, match="at least 2"):
        segment_centreline(0.1, 0.0, 10.0, 1)
