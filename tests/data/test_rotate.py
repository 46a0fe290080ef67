"""Rotations of shapes (data.rotate): the training augmentation and turned test shapes."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from rfmnet.data.datamodule import ShapePairDataModule
from rfmnet.data.rotate import (
    Rotation,
    axis_rotation,
    eval_rotation,
    random_rotation,
    up_rotation,
)
from rfmnet.errors import ConfigError


def _dm(folder, stage="fit", **kw) -> ShapePairDataModule:
    kw = {"k": 16, "preprocess": {"k": 16}, "n_workers": 1, "progress": False, **kw}
    dm = ShapePairDataModule(name=folder.name, root=str(folder.parent), val_split="none", **kw)
    dm.setup(stage)
    return dm


def _is_rotation(R: np.ndarray) -> bool:
    return np.allclose(R @ R.T, np.eye(3), atol=1e-12) and np.isclose(np.linalg.det(R), 1.0)


@pytest.mark.parametrize(
    ("axis", "moved", "onto"), [("z", 0, 1), ("x", 1, 2), ("y", 2, 0)]
)  # a quarter turn about each axis: the right-handed cycle x -> y -> z -> x
def test_a_quarter_turn_moves_the_next_axis_and_fixes_its_own(axis, moved, onto):
    R = axis_rotation(axis, 90)
    assert _is_rotation(R)
    np.testing.assert_allclose(R @ np.eye(3)[moved], np.eye(3)[onto], atol=1e-12)
    a = "xyz".index(axis)
    np.testing.assert_allclose(R @ np.eye(3)[a], np.eye(3)[a], atol=1e-12)
    np.testing.assert_allclose(axis_rotation(axis, 30) @ axis_rotation(axis, 60), R, atol=1e-12)


@pytest.mark.parametrize("up", ["x", "y", "z", "-x", "-y", "-z", "+y"])
def test_the_up_turn_puts_the_named_axis_on_plus_z(up):
    R = up_rotation(up)
    axis = np.eye(3)["xyz".index(up[-1])] * (-1 if up.startswith("-") else 1)
    assert _is_rotation(R)
    np.testing.assert_allclose(R @ axis, [0, 0, 1], atol=1e-12)
    with pytest.raises(ConfigError, match="stand along"):
        up_rotation("up")


def test_random_rotations_are_uniform_about_their_axis_and_on_so3():
    rng = np.random.default_rng(0)
    about_z = [random_rotation("z", rng) for _ in range(2000)]
    assert all(_is_rotation(R) and np.allclose(R[2], [0, 0, 1]) for R in about_z)
    angles = np.degrees(np.arctan2([R[1, 0] for R in about_z], [R[0, 0] for R in about_z]))
    assert np.histogram(angles, bins=4, range=(-180, 180))[0].min() > 430  # 500 expected each
    any_ = np.stack([random_rotation("so3", rng) for _ in range(4000)])
    assert all(_is_rotation(R) for R in any_)
    # Haar measure: every entry averages 0, and the rotation angle t has density
    # (1 - cos t) / pi on [0, pi]: P(t < 90 deg) = (pi / 2 - 1) / pi = 0.182
    assert np.abs(any_.mean(0)).max() < 0.05
    t = np.arccos(np.clip((np.trace(any_, axis1=1, axis2=2) - 1) / 2, -1, 1))
    assert abs((t < np.pi / 2).mean() - (np.pi / 2 - 1) / np.pi) < 0.02


def test_bad_rotation_settings_are_config_errors(make_dataset):
    with pytest.raises(ConfigError, match="axis"):
        Rotation("w")
    with pytest.raises(ConfigError, match="so3"):
        Rotation("so3", 90.0)
    with pytest.raises(ConfigError, match="test_rotate"):
        eval_rotation("quarter")
    folder = make_dataset("ROT", n_shapes=3, subdivisions=2)
    with pytest.raises(ConfigError, match="input_features=xyz"):  # HKS does not change
        ShapePairDataModule(name="ROT", root=str(folder.parent), rotate_augment="z")
    with pytest.raises(ConfigError, match="axis"):
        ShapePairDataModule(name="ROT", root=str(folder.parent), feature="xyz", rotate_augment="up")


def test_training_pairs_are_turned_about_the_axis_by_draws_of_pass_item_and_side(make_dataset):
    folder = make_dataset("ROT", n_shapes=3, subdivisions=2)
    plain = _dm(folder, feature="xyz")
    dm = _dm(folder, feature="xyz", rotate_augment="z")
    loader = dm.train_dataloader()  # no cloud twins: the items still carry their pass
    assert dm.train_sampler.tag_pass and not plain.train_dataloader().sampler.tag_pass
    first, second = list(loader), list(loader)
    base = plain.train_pairs()
    turns = []
    for e, items in enumerate((first, second)):
        for n, item in enumerate(items):
            i = dm.train_sampler.order(e)[n]
            ref = base[i]
            assert tuple(item["index"]) == ref["index"]
            for side in ("x", "y"):
                got, want = item[side], ref[side]
                R = dm.rotation.matrix(e, i, "xy".index(side))
                # the features are the turned vertices; only the vertices and features change
                torch.testing.assert_close(got["feat"], want["feat"] @ torch.tensor(R.T).float())
                torch.testing.assert_close(got["verts"], got["feat"])
                torch.testing.assert_close(got["feat"][:, 2], want["feat"][:, 2])
                assert torch.equal(got["evecs"], want["evecs"])
                turns.append(np.degrees(np.arctan2(R[1, 0], R[0, 0])))
    assert len(set(np.round(turns, 6))) == len(turns)  # each side of each visit its own angle
    # the same pass the same way in a new module (a resumed run); plain indices never turned
    again = _dm(folder, feature="xyz", rotate_augment="z")
    for a, b in zip(list(again.train_dataloader()), first, strict=True):
        assert torch.equal(a["x"]["feat"], b["x"]["feat"])
    torch.testing.assert_close(dm.train_pairs()[0]["x"]["feat"], base[0]["x"]["feat"])


def test_rotation_keeps_the_cloud_swaps_of_the_same_run(make_dataset):
    folder = make_dataset("ROT", n_shapes=3, subdivisions=2)
    clouds = _dm(folder, feature="xyz", cloud_augment=0.5)
    both = _dm(folder, feature="xyz", cloud_augment=0.5, rotate_augment="z")
    names = [(b["x"]["name"], b["y"]["name"]) for b in clouds.train_dataloader()]
    assert names == [(b["x"]["name"], b["y"]["name"]) for b in both.train_dataloader()]


def test_turned_test_shapes_are_rigid_copies_and_every_split_else_is_upright(make_dataset):
    folder = make_dataset("ROT", n_shapes=4, subdivisions=2, split=(2, 2))
    upright = _dm(folder, "test")
    quarter = _dm(folder, "test", test_rotate=90)
    randomly = _dm(folder, "test", test_rotate="random", test_rotate_axis="so3")
    for a, b, c in zip(upright.test_set, quarter.test_set, randomly.test_set, strict=True):
        np.testing.assert_allclose(b.verts, a.verts @ axis_rotation("z", 90).T, atol=1e-6)
        R = Rotation("so3", None, 0).of_shape(a.name)
        np.testing.assert_allclose(c.verts, a.verts @ R.T, atol=1e-6)
        assert np.array_equal(b.evecs, a.evecs)
        np.testing.assert_allclose(b.gradX.toarray(), a.gradX.toarray(), atol=1e-6)
    first, second = randomly.test_set.names[:2]
    assert not np.allclose(Rotation("so3").of_shape(first), Rotation("so3").of_shape(second))
    # the cached, upright shapes are untouched: a new module reads them upright again
    np.testing.assert_array_equal(_dm(folder, "test").test_set[0].verts, upright.test_set[0].verts)
    turned = _dm(folder, "fit", test_rotate=90)
    np.testing.assert_array_equal(turned.train_set[0].verts, _dm(folder).train_set[0].verts)


def test_pairs_turned_together_stay_aligned(make_dataset):
    folder = make_dataset("ROT", n_shapes=3, subdivisions=2)
    dm = _dm(folder, feature="xyz", rotate_augment="z", rotate_pairs="together")
    base = _dm(folder, feature="xyz").train_pairs()
    for n, item in enumerate(dm.train_dataloader()):
        i = dm.train_sampler.order(0)[n]
        R = torch.tensor(dm.rotation.matrix(0, i, 0).T).float()
        for side in ("x", "y"):  # one turn, the draw of side 0, for both shapes
            torch.testing.assert_close(item[side]["feat"], base[i][side]["feat"] @ R)
    with pytest.raises(ConfigError, match="rotate_pairs"):
        ShapePairDataModule(name="ROT", root=str(folder.parent), rotate_pairs="both")
