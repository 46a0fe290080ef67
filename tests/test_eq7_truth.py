"""Eq. 7 of a hard map (``docs/results/scripts/eq7_truth.py``): zero for the identity and for an
isometry of the shape, growing as the map moves away from one."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import trimesh
from docscripts import load_script
from scipy.spatial import cKDTree

from rfmnet.fmap.spectrum import Spectrum
from rfmnet.geometry.eigen import eigendecomposition
from rfmnet.geometry.laplacian import laplacian_and_mass


@pytest.fixture(scope="module")
def script():
    return load_script("eq7_truth")


@pytest.fixture(scope="module")
def sphere():
    m = trimesh.creation.icosphere(3)
    verts, faces = np.asarray(m.vertices, np.float64), np.asarray(m.faces, np.int64)
    L, mass = laplacian_and_mass(verts, faces)
    # k = 30 ends between two eigenvalue clusters of the icosphere, so that its mirror symmetry
    # maps the basis onto itself
    evals, evecs = eigendecomposition(L, mass, 30)
    spec = Spectrum(torch.as_tensor(evecs), torch.as_tensor(evals), torch.as_tensor(mass))
    return verts, faces, spec


def test_identity_and_isometry_score_zero_and_wrong_maps_more(script, sphere):
    verts, faces, spec = sphere
    n = len(verts)
    ident = np.arange(n)
    mirror = cKDTree(verts).query(verts * np.array([-1.0, 1.0, 1.0]))[1]  # the sphere's own
    assert np.abs(verts[mirror] - verts * [-1, 1, 1]).max() < 1e-9
    rng = np.random.default_rng(0)
    ring = {i: set() for i in range(n)}
    for a, b, c in faces:
        ring[a] |= {b, c}
        ring[b] |= {a, c}
        ring[c] |= {a, b}
    # jitter: about 30 % of the vertices sent one ring off
    jitter = np.array([rng.choice(sorted(ring[i])) if rng.random() < 0.3 else i for i in ident])
    shuffle = rng.permutation(n)

    def loss(rows_y):
        return script.hard_map_loss(spec, spec, ident, rows_y)

    energy = float(spec.evecs.square().mean())  # Eq. 7 of a map that reconstructs nothing
    assert loss(ident) < 1e-10 * energy
    assert loss(mirror) < 1e-10 * energy  # a rigid symmetry is an isometry: as good a map
    assert 0.01 * energy < loss(jitter) < 0.2 * energy
    assert loss(shuffle) > 0.8 * energy  # a random map reconstructs nothing of the basis
    # rows that repeat vertices (a .vts indexing a finer template) leave the identity at zero,
    # and the script keeps each source vertex once (its first row), without the unusable rows
    rows = np.concatenate([ident, ident[:100]])
    assert script.hard_map_loss(spec, spec, rows, rows) < 1e-10 * energy
    # the truth as the model maps it (nearest neighbour in the embedding): the identity back
    assert (script.truth_as_the_model_maps(spec, spec, ident, ident) == ident).all()
    cx, cy = script.ground_truth_rows(np.array([3, 1, 3, -1, 2, 1]), np.array([7, 5, 9, 4, -1, 6]))
    assert cx.tolist() == [1, 3] and cy.tolist() == [5, 7]
