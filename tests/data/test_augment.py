"""Point-cloud augmentation of the training pairs (data.augment, PairDataset, EpochSampler)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.spatial
import torch
from benchdata import ellipsoid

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


def test_scan_twins_lose_their_patches_and_the_rows_inside_them(make_dataset):
    folder = make_dataset("AUG", n_shapes=2, subdivisions=3)
    scan = {"noise": 0.01, "min_holes": 2, "max_holes": 2, "min_hole_area": 0.05}
    scan["max_hole_area"] = 0.06
    dm = _dm(folder, cloud_augment=1.0, cloud_scan=scan)
    clean = _dm(folder, cloud_augment=1.0)
    for t in range(2):
        mesh, twin, plain = dm.train_set[t], dm.train_clouds[t], clean.train_clouds[t]
        assert twin.is_cloud and twin.name.endswith("~scan0")
        # two patches of 5-6 % each: the twin has 88-90 % of the mesh's density's points
        assert 0.86 * mesh.n_verts <= twin.n_verts <= 0.91 * mesh.n_verts, twin.n_verts
        # the rows inside a patch have no ground truth on the twin, the others do
        lost = twin.corres < 0
        assert 0.07 <= lost.mean() <= 0.16, lost.mean()
        assert (plain.corres >= 0).all()
    item = dm.train_pairs()[(0, 1)]
    assert item["x"]["name"].endswith("~scan0") and item["x"]["faces"].shape[0] == 0


def test_scan_like_clouds_are_the_clean_sample_plus_the_noise():
    from rfmnet.data.augment import scan_like
    from rfmnet.data.humans import ScanConfig

    verts, faces = ellipsoid(4)
    diagonal = np.linalg.norm(verts.max(0) - verts.min(0))
    clean, kept = scan_like(verts, faces, np.random.default_rng(3), ScanConfig(noise=0))
    noisy, kept2 = scan_like(verts, faces, np.random.default_rng(3), ScanConfig(noise=0.01))
    np.testing.assert_array_equal(kept, kept2)  # the same patches and points ...
    step = noisy - clean  # ... moved by the noise alone, sigma 1 % of the diagonal per axis
    assert abs(step.std() / diagonal - 0.01) < 0.0005 and abs(step.mean()) < 0.001 * diagonal
    # 2-4 patches of 2.5-3.5 % of the area: the points and the kept vertices agree on it
    fraction = len(clean) / len(verts)
    assert 0.85 < fraction < 0.96 and abs(kept.mean() - fraction) < 0.02, (fraction, kept.mean())
    # a lost vertex is farther from every point than a kept one (it lies in a patch)
    tree = scipy.spatial.cKDTree(clean)
    d = tree.query(verts)[0]
    assert np.median(d[~kept]) > 3 * np.median(d[kept])


def test_scan_twin_settings_are_checked(make_dataset):
    folder = make_dataset("AUG", n_shapes=3, subdivisions=2)
    root = str(folder.parent)
    with pytest.raises(ConfigError, match="cloud_augment"):
        ShapePairDataModule(name="AUG", root=root, cloud_scan=True)
    with pytest.raises(ConfigError, match="unknown fields \\['nosie'\\]"):
        ShapePairDataModule(name="AUG", root=root, cloud_augment=0.5, cloud_scan={"nosie": 0.1})
    for layout in ("val_copies", "copies", "null_pose", "points"):  # not a twin's settings
        with pytest.raises(ConfigError, match=f"unknown fields \\['{layout}'\\]"):
            ShapePairDataModule(name="AUG", root=root, cloud_augment=0.5, cloud_scan={layout: 1})
    with pytest.raises(ConfigError, match="max_draws=0"):
        ShapePairDataModule(name="AUG", root=root, cloud_augment=0.5, cloud_scan={"max_draws": 0})
    with pytest.raises(ConfigError, match="noise"):
        ShapePairDataModule(name="AUG", root=root, cloud_augment=0.5, cloud_scan={"noise": 0.5})
    off = ShapePairDataModule(name="AUG", root=root, cloud_augment=0.5, cloud_scan=False)
    assert off.cloud_scan is None
