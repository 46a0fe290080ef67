"""The mirrored ground truth of generated humans (``rfmnet.data.humans.mirror``), on a small
mirror-symmetric template: the mirror map, the written files, and the refusals."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from rfmnet.data.humans.mirror import main, mirrored_rows, template_mirror, write_mirrored_truth
from rfmnet.data.shapeset import ShapeSet
from rfmnet.errors import ConfigError, CorrespondenceError
from rfmnet.geometry.io import write_off
from rfmnet.geometry.preprocess import PreprocessConfig


def _symmetric_template() -> tuple[np.ndarray, np.ndarray]:
    """An icosphere stretched and bent symmetrically in x (so it mirrors onto itself across
    x = 0 but not across the other planes)."""
    m = trimesh.creation.icosphere(2)
    v = np.asarray(m.vertices, np.float64)
    x, y, z = v.T
    v = np.stack([1.5 * x, y + 0.3 * x**2 + 0.2 * z, z + 0.1 * y**3], axis=1)
    return v, np.asarray(m.faces, np.int64)


def _generated_folder(root, template, faces, n_shapes=2, seed=0):
    """A folder as the generator writes it: the template's vertices shuffled and moved a little
    per shape, ``.vts`` row r = the shape's vertex of template vertex r, and a manifest."""
    rng = np.random.default_rng(seed)
    folder = root / "HUMANS_t"
    (folder / "off").mkdir(parents=True)
    (folder / "corres").mkdir()
    for s in range(n_shapes):
        perm = rng.permutation(len(template))  # shape vertex p is template vertex perm[p]
        inv = np.argsort(perm)
        verts = template[perm] + 0.01 * rng.normal(size=template.shape)
        write_off(folder / "off" / f"s{s:02d}_p00.off", verts, inv[faces])
        np.savetxt(folder / "corres" / f"s{s:02d}_p00.vts", inv + 1, fmt="%d")
    manifest = {"generator": "rfmnet.data.humans", "template": {"topology": "notoes"}}
    (folder / "manifest.json").write_text(json.dumps(manifest))
    return folder


def test_the_mirror_of_a_symmetric_template_is_an_involution_onto_the_reflections():
    v, _ = _symmetric_template()
    mirror = template_mirror(v)
    assert (mirror[mirror] == np.arange(len(v))).all()
    np.testing.assert_allclose(v[mirror], v * [-1, 1, 1], atol=1e-12)
    assert (mirror != np.arange(len(v))).sum() > len(v) // 2  # most vertices are off the plane
    with pytest.raises(CorrespondenceError, match="not mirror-symmetric across axis 1"):
        template_mirror(v, axis=1)
    with pytest.raises(CorrespondenceError, match="rows of this .vts are not the template's"):
        mirrored_rows(np.arange(5), mirror)


def test_written_files_give_the_vertex_at_the_mirror_image_and_the_reader_takes_them(tmp_path):
    template, faces = _symmetric_template()
    folder = _generated_folder(tmp_path, template, faces)
    mirror = template_mirror(template)
    assert write_mirrored_truth(folder, mirror) == 2
    sets = ShapeSet(
        tmp_path,
        "HUMANS_t",
        split="all",
        preprocess=PreprocessConfig(k=8, gradients=False),
        n_workers=1,
        progress=False,
    )
    for i in range(2):
        corres = np.loadtxt(folder / "corres" / f"s{i:02d}_p00.vts", dtype=np.int64) - 1
        sym = np.loadtxt(folder / "corres_sym" / f"s{i:02d}_p00.sym.vts", dtype=np.int64) - 1
        np.testing.assert_array_equal(sym, corres[mirror])  # row r: template vertex mirror[r]
        raw = np.asarray(trimesh.load(folder / "off" / f"s{i:02d}_p00.off", process=False).vertices)
        np.testing.assert_allclose(raw[sym], template * [-1, 1, 1], atol=0.06)  # the reflection
        assert sets[i].corres_sym is not None and len(sets[i].corres_sym) == len(template)
    # the mirrored map is exact against the mirrored rows and wrong against the true ones
    cy_sym = sets.pair_corres_sym(0, sets, 1)
    cx, cy = sets.pair_corres(0, sets, 1)
    assert (cy_sym != cy).mean() > 0.5 and len(cy_sym) == len(cx)


def test_a_folder_the_generator_did_not_write_is_refused_untouched(tmp_path, monkeypatch):
    template, faces = _symmetric_template()
    folder = _generated_folder(tmp_path, template, faces)
    (folder / "manifest.json").unlink()
    before = sorted(p.name for p in folder.rglob("*"))
    with pytest.raises(ConfigError, match="not written by the humans generator"):
        write_mirrored_truth(folder, template_mirror(template))
    assert sorted(p.name for p in folder.rglob("*")) == before
    import rfmnet.data.humans.model as model

    def no_model(*a, **k):  # the refusal comes before anny's model is loaded (or built)
        raise AssertionError("the body model was loaded")

    monkeypatch.setattr(model, "load_body_model", no_model)
    assert main([str(folder)]) == 2  # the command says so and fails
    assert sorted(p.name for p in folder.rglob("*")) == before
    (folder / "manifest.json").write_text('{"generator": "rfmnet.data.humans", "complete": false}')
    with pytest.raises(ConfigError, match="unfinished generation"):  # a placeholder manifest
        write_mirrored_truth(folder, template_mirror(template))
    assert not (folder / "corres_sym").exists()


def test_rows_that_are_not_the_templates_are_refused_before_any_file_is_written(tmp_path):
    template, faces = _symmetric_template()
    folder = _generated_folder(tmp_path, template, faces)
    np.savetxt(folder / "corres" / "s01_p00.vts", np.arange(1, 11), fmt="%d")  # 10 rows
    with pytest.raises(CorrespondenceError, match=r"s01_p00.vts: 10 ground-truth rows"):
        write_mirrored_truth(folder, template_mirror(template))
    assert not (folder / "corres_sym").exists()


def test_the_command_mirrors_with_the_body_models_template(tmp_path, monkeypatch):
    import types

    import torch

    import rfmnet.data.humans.model as model

    template, faces = _symmetric_template()
    folder = _generated_folder(tmp_path, template, faces)
    fake = types.SimpleNamespace(
        model=types.SimpleNamespace(template_vertices=torch.tensor(template))
    )
    monkeypatch.setattr(model, "load_body_model", lambda topology: fake)
    assert main([str(folder)]) == 0
    corres = np.loadtxt(folder / "corres" / "s00_p00.vts", dtype=np.int64)
    sym = np.loadtxt(folder / "corres_sym" / "s00_p00.sym.vts", dtype=np.int64)
    np.testing.assert_array_equal(sym, corres[template_mirror(template)])
