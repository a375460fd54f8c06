"""Interpolation stencils on a regular lattice: the nodes around a point and their weights.

A point is given in lattice units, u = (x - lower) / h per axis, and clamped into the lattice
box [0, steps] (steps: spacings per axis). Two stencils, traceable, for any N:
- multilinear (`linear_cell`, `linear_corners`): the cell [i0, i0 + 1]^N holding u and its 2^N
  corners, weighted prod_a (w_a or 1 - w_a) with w = u - i0; exact at vertices, error O(h^2);
- tensor-cubic (`cubic_stencil`): the 4^N nodes i0 + {0, 1, 2, 3}^N, per axis the 4-point
  stencil centred on u's cell and shifted inwards at the box's faces, weighted by the product
  of the 4-point Lagrange weights per axis (`lagrange4`); exact at vertices and on cubics,
  error O(h^4); whole where steps >= 3 on every axis.
Each caller gathers the node values its own way (a dense lattice in `envs.interpolation`, a
hierarchy's sparse levels in `operational.flight`) and sums the terms in the order given.
"""

from __future__ import annotations

import itertools

import jax
import jax.numpy as jnp


def linear_cell(u: jax.Array, steps: jax.typing.ArrayLike) -> tuple[jax.Array, jax.Array]:
    """The multilinear cell of u float[N] (clamped into [0, steps], steps >= 1 per axis).

    Returns:
      (lower corner i0 int32[N], fractions w = u - i0 float[N] in [0, 1]).
    """
    u = jnp.clip(u, 0.0, steps)
    i0 = jnp.minimum(jnp.floor(u), steps - 1).astype(jnp.int32)
    return i0, u - i0


def linear_corners(i0: jax.Array, w: jax.Array) -> list[tuple[jax.Array, jax.Array]]:
    """The cell's 2^N corners in C order, each (multi-index int32[N], weight float[])."""
    out = []
    for corner in itertools.product((0, 1), repeat=w.shape[-1]):
        c = jnp.asarray(corner, jnp.int32)
        out.append((i0 + c, jnp.prod(jnp.where(c == 1, w, 1.0 - w))))
    return out


def lagrange4(t: jax.Array) -> jax.Array:
    """The 4-point Lagrange weights float[N, 4] at t float[N] on the nodes 0, 1, 2, 3."""
    return jnp.stack([-(t - 1) * (t - 2) * (t - 3) / 6, t * (t - 2) * (t - 3) / 2,
                      -t * (t - 1) * (t - 3) / 2, t * (t - 1) * (t - 2) / 6], axis=-1)


def cubic_stencil(u: jax.Array, steps: jax.typing.ArrayLike) -> tuple[jax.Array, jax.Array]:
    """The tensor-cubic stencil of u float[N] (clamped into [0, steps]).

    Returns:
      (nodes int[4^N, N] in C order of the offsets {0, 1, 2, 3}^N, weights float[4^N]).
    """
    u = jnp.clip(u, 0.0, steps)
    i0 = jnp.clip(jnp.floor(u).astype(jnp.int32) - 1, 0, jnp.maximum(steps - 3, 0))
    w = lagrange4(u - i0)  # [N, 4]: u on the stencil's nodes 0, 1, 2, 3, per axis
    offsets = jnp.asarray(list(itertools.product(range(4), repeat=u.shape[-1])), jnp.int32)
    weight = jnp.prod(jnp.take_along_axis(w, offsets.T, axis=1), axis=0)  # [4^N]
    return i0 + offsets, weight
