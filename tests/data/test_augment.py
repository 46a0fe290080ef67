"""Point-cloud augmentation of the training pairs (data.augment, PairDataset, EpochSampler)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.spatial
import torch

from rfmnet.data.datamodule import EpochSampler, ShapePairDataModule
from rfmnet.errors import ConfigError
from rfmnet.geometry.sampling import sample_surface


def _dm(folder, **kw) -> ShapePairDataModule:
    kw = {"k": 16, "preprocess": {"k": 16}, "n_workers": 1, "progress": False, **kw}
    dm = ShapePairDataModule(name=folder.name, root=str(folder.parent), val_split="none", **kw)
    dm.setup("fit")
    return dm


def _names(loader) -> list[tuple[str, str]]:
    return [(b["x"]["name"], b["y"]["name"]) for b in loader]


def _pass(dm: ShapePairDataModule) -> list[tuple[str, str]]:
    return _names(dm.train_dataloader())  # a new loader: its first pass


def test_surface_samples_lie_on_their_faces_uniformly_by_area():
    verts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 0], [3, 0, 0], [0, 3, 0.0]])
    faces = np.array([[0, 1, 2], [3, 4, 5]])  # areas 0.5 and 4.5
    pts, face, bary = sample_surface(verts, faces, 20000, np.random.default_rng(0))
    np.testing.assert_allclose(bary.sum(1), 1.0)
    assert (bary >= 0).all()
    np.testing.assert_allclose(np.einsum("nc,ncd->nd", bary, verts[faces[face]]), pts, atol=1e-12)
    assert abs((face == 1).mean() - 0.9) < 0.01
    big = pts[face == 1]
    assert abs((big[:, 0] + big[:, 1] < 1.5).mean() - 0.25) < 0.02  # 1.5^2 / 3^2 of its area


def test_twins_are_clouds_of_the_same_bodies_with_their_ground_truth(make_dataset):
    folder = make_dataset("AUG", n_shapes=3, subdivisions=3)
    dm = _dm(folder, cloud_augment=1.0, cloud_copies=2)
    twins, meshes = dm.train_clouds, dm.train_set
    assert len(twins) == 6 and twins.names[4] == "shape_001~cloud1"
    for t in range(6):
        mesh, twin = meshes[t % 3], twins[t]
        assert twin.is_cloud and twin.n_verts == mesh.n_verts
        # both are centred and at unit area: the ground-truth points of a row nearly coincide
        ok = (mesh.corres >= 0) & (twin.corres >= 0)
        assert ok.mean() == 1.0
        gap = np.linalg.norm(mesh.verts[mesh.corres] - twin.verts[twin.corres], axis=1)
        spacing = scipy.spatial.cKDTree(twin.verts).query(twin.verts, k=2)[0][:, 1].mean()
        assert np.median(gap) < spacing, (np.median(gap), spacing)
    assert not np.allclose(twins[0].verts, twins[3].verts)  # two copies, two samples
    # every shape of every pair swapped (p = 1), the pair's ground truth from the twins
    item = dm.train_pairs()[(0, 0)]
    assert item["x"]["faces"].shape[0] == 0 and item["y"]["faces"].shape[0] == 0
    assert item["x"]["corres"].shape == item["y"]["corres"].shape


def test_swaps_depend_on_pass_and_pair_only_and_survive_a_resume(make_dataset):
    folder = make_dataset("AUG", n_shapes=4, subdivisions=2)
    plain = _dm(folder)
    dm = _dm(folder, cloud_augment=0.5)
    assert all("~" not in x + y for x, y in _pass(plain))  # off: never a twin
    loader = dm.train_dataloader()
    first = _names(loader)
    swapped = sum(("~" in x) + ("~" in y) for x, y in first)
    assert 4 <= swapped <= 20  # 24 shapes, p = 0.5
    second = _names(loader)
    assert first != second  # the next pass draws anew ...
    again = _dm(folder, cloud_augment=0.5)
    assert _pass(again) == first  # ... and the same pass the same way
    # a resume in the middle of pass 1 continues with the same items
    resumed = _dm(folder, cloud_augment=0.5)
    resumed.train_dataloader()
    resumed.train_sampler.load_state_dict({"epoch": 1, "consumed": 5})
    loader = resumed._loader(resumed.train_pairs(), resumed.train_sampler)
    assert _names(loader) == second[5:]
    # the default path is untouched: plain indices, the same tensors as before
    assert EpochSampler(4, 0).order(0) == list(EpochSampler(4, 0))
    a, b = plain.train_pairs()[3], dm.train_pairs()[3]
    assert torch.equal(a["x"]["evecs"], b["x"]["evecs"]) and a["index"] == b["index"]


def test_bad_settings_are_config_errors(make_dataset):
    folder = make_dataset("AUG", n_shapes=3, subdivisions=2)
    with pytest.raises(ConfigError, match="cloud_augment"):
        ShapePairDataModule(name="AUG", root=str(folder.parent), cloud_augment=1.5)
    with pytest.raises(ConfigError, match="cloud_copies"):
        ShapePairDataModule(name="AUG", root=str(folder.parent), cloud_augment=0.5, cloud_copies=0)
    with pytest.raises(ConfigError, match="partial"):
        ShapePairDataModule(
            name="AUG", root=str(folder.parent), cloud_augment=0.5, pairs="partial", full_name="X"
        )
    dm = _dm(folder, cloud_augment=0.5)
    with pytest.raises(ConfigError, match="fmnet_sup"):
        dm.add_loss_inputs(dm.train_pairs()[(0, 0)], {"geo_rows"})
