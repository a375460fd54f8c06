"""The lattice stencils: nodes inside the box, weights a partition of unity that reproduce
the point (and, for the cubic, cubics), the point clamped into the box first."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

from multires_q.discretization import stencil

STEPS = np.array([3, 5, 8])  # spacings per axis; the cubic needs >= 3


def points() -> np.ndarray:
    """Points in lattice units, inside the box, on its vertices and faces, and beyond it."""
    rng = np.random.default_rng(0)
    inside = rng.uniform(0, STEPS, (40, 3))
    vertices = rng.integers(0, STEPS + 1, (10, 3)).astype(float)
    beyond = rng.uniform(-2, STEPS + 2, (20, 3))
    return np.concatenate([inside, vertices, beyond, [np.zeros(3), STEPS.astype(float)]])


@pytest.mark.parametrize("u", points())
def test_linear_corners_are_the_cell_around_the_clamped_point_and_reproduce_it(u):
    clamped = np.clip(u, 0, STEPS)
    corners = stencil.linear_corners(*stencil.linear_cell(jnp.asarray(u), jnp.asarray(STEPS)))
    nodes = np.stack([np.asarray(c) for c, _ in corners])
    weights = np.array([float(w) for _, w in corners])
    assert len(corners) == 2 ** 3 and np.all(nodes >= 0) and np.all(nodes <= STEPS)
    assert np.all(nodes.max(0) - nodes.min(0) == 1) and np.all(weights >= 0)
    np.testing.assert_allclose(weights.sum(), 1.0, rtol=0, atol=1e-14)
    np.testing.assert_allclose(weights @ nodes, clamped, rtol=0, atol=1e-13)


@pytest.mark.parametrize("u", points())
def test_cubic_stencil_is_inside_the_box_and_reproduces_a_cubic_at_the_clamped_point(u):
    clamped = np.clip(u, 0, STEPS)
    nodes, weights = (np.asarray(a) for a in stencil.cubic_stencil(jnp.asarray(u),
                                                                   jnp.asarray(STEPS)))
    assert nodes.shape == (4 ** 3, 3) and np.all(nodes >= 0) and np.all(nodes <= STEPS)
    assert np.all(nodes.max(0) - nodes.min(0) == 3)
    f = lambda k: k[..., 0] ** 3 - 2 * k[..., 1] ** 2 * k[..., 0] + k[..., 2] ** 3  # noqa: E731
    np.testing.assert_allclose(weights.sum(), 1.0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(weights @ f(nodes), f(clamped), rtol=0, atol=1e-9)


def test_lagrange_weights_select_the_node_they_stand_on():
    np.testing.assert_array_equal(np.asarray(stencil.lagrange4(jnp.arange(4.0))), np.eye(4))
