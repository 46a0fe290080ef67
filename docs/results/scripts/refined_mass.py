"""Where the Sinkhorn of the shipped model sends the source's area on a locally refined target.

    python docs/results/scripts/refined_mass.py      # needs data/HUMANS and data/HUMANS_dense

For the first three pairs of ``HUMANS_dense/test.txt`` (isotropic source from ``HUMANS``,
refined target from ``HUMANS_dense``): the refined regions (target vertices whose lumped area is
below the isotropic remeshing's median / 2.5), their share of the vertices and of the area, and
the share of the source's area that the soft map ``P`` transports there (``a^T P`` summed over
those vertices) with uniform and with area marginals. One thread; about a minute.
"""

from pathlib import Path

import numpy as np
import torch

from rfmnet.evaluation import model_mesh_normals
from rfmnet.fmap.spectrum import Spectrum
from rfmnet.geometry.io import read_shape
from rfmnet.geometry.preprocess import PreprocessConfig, preprocess_files
from rfmnet.lit.predict import load_model, model_tensors
from rfmnet.pretrained import resolve_checkpoint

torch.set_num_threads(1)
model = load_model(resolve_checkpoint("pretrained"))
names = Path("data/HUMANS_dense/test.txt").read_text().split()[:6]
cfg = PreprocessConfig(k=128, mesh_normals=model_mesh_normals(model) or "area")


def prep(folder, name):
    v, f = read_shape(f"data/{folder}/off/{name}.off")
    return preprocess_files([(name, v, f)], cfg, None, 1, False)[0]


for a, b in zip(names[::2], names[1::2], strict=True):
    src, tgt = prep("HUMANS", a), prep("HUMANS_dense", b)
    base = prep("HUMANS", b)
    small = tgt.mass < np.median(base.mass) / 2.5  # vertices of the refined regions
    share_v, share_a = small.mean(), tgt.mass[small].sum() / tgt.mass.sum()
    tx, ty = model_tensors(model, src), model_tensors(model, tgt)
    with torch.no_grad():
        fx, fy = model.features(tx), model.features(ty)
        sx, sy = Spectrum.from_shape_tensors(tx), Spectrum.from_shape_tensors(ty)
        out = {}
        for marg in ("uniform", "area"):
            model.fmap.marginals = marg
            P = model.fmap(fx, fy, sx, sy).P
            P = P if isinstance(P, torch.Tensor) else P.dense()
            w = torch.as_tensor(src.mass / src.mass.sum(), dtype=P.dtype)
            col = (w @ P).numpy()  # the source's area landing on each target vertex
            out[marg] = col[small].sum()
    print(
        f"{a}->{b}: target {tgt.n_verts} verts; refined regions: {share_v:.1%} of the vertices, "
        f"{share_a:.1%} of the area; source area sent there: uniform {out['uniform']:.1%}, "
        f"area {out['area']:.1%}",
        flush=True,
    )
