"""The anny body model, built once per process and cached on disk; subjects, posing, collisions.

anny builds its model data from MakeHuman sources the first time (about 3 minutes and 1.8 GB of
RAM, about 760 MB written to its cache) and loads it in seconds afterwards. anny reads the
cache location from ``ANNY_CACHE_DIR`` when it is imported (default ``~/.cache/anny``); here the
default is ``~/.cache/rfmnet/anny`` unless ``ANNY_CACHE_DIR`` is set, and it is passed to anny
with ``anny.paths.set_anny_cache_path`` rather than through the environment.

Only the generating (parent) process imports torch and anny; workers get numpy arrays.
"""

from __future__ import annotations

import functools
import logging
import os
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rfmnet.data.humans.poses import SIDE_BONES

logger = logging.getLogger(__name__)

#: Phenotype parameters of anny's default model (each in [0, 1]).
PHENOTYPE_KEYS = ("gender", "age", "muscle", "weight", "height", "proportions")


def anny_cache_dir() -> Path:
    """Where anny's built model data lives: ``$ANNY_CACHE_DIR`` or ``~/.cache/rfmnet/anny``."""
    env = os.environ.get("ANNY_CACHE_DIR")
    return Path(env).expanduser() if env else Path.home() / ".cache" / "rfmnet" / "anny"


def model_is_cached(cache_dir: Path | None = None) -> bool:
    """Whether anny's compacted model data is already in the cache (so loading takes seconds).
    Approximate: it does not check that the cached entry is the one for this topology."""
    cache_dir = anny_cache_dir() if cache_dir is None else Path(cache_dir)
    return any(cache_dir.glob("v*/build_compact_model_data_*.safetensors"))


@dataclass(frozen=True)
class Subject:
    """One body: anny phenotype parameters and the morphological age they were drawn for."""

    index: int
    phenotype: Mapping[str, float]
    morphological_age: float

    def as_dict(self) -> dict:
        """JSON-ready dict."""
        return {
            "id": f"s{self.index:02d}",
            "morphological_age": round(self.morphological_age, 6),
            "phenotype": {k: round(float(self.phenotype[k]), 9) for k in PHENOTYPE_KEYS},
        }


class BodyModel:
    """anny's full-body model on one topology, with posing and self-intersection tests.

    Args:
        topology: anny topology (``"notoes"``: 12,272 vertices, watertight, one component).
        cache_dir: anny's cache (default ``anny_cache_dir()``).
    """

    def __init__(self, topology: str = "notoes", cache_dir: Path | None = None) -> None:
        try:  # anny's skinning and collision kernels use NVIDIA warp; silence its banner
            import warp

            warp.config.quiet = True  # warp < 1.10
            if hasattr(warp, "LOG_WARNING"):  # warp >= 1.10: kernel-load messages too
                warp.config.log_level = warp.LOG_WARNING
        except ImportError:  # pragma: no cover - anny falls back to plain torch skinning
            pass
        import anny
        import anny.paths
        import torch

        cache_dir = anny_cache_dir() if cache_dir is None else Path(cache_dir)
        cache_dir.mkdir(parents=True, exist_ok=True)
        anny.paths.set_anny_cache_path(cache_dir)
        cached = model_is_cached(cache_dir)
        if not cached:
            logger.info(
                "building the anny body model (first time only: ~3 min, ~1.8 GB RAM, ~760 MB "
                "cached in %s)",
                cache_dir,
            )
        start = time.perf_counter()
        self.model = anny.Anny(topology=topology)
        self.build_seconds = time.perf_counter() - start
        logger.log(
            logging.DEBUG if cached else logging.INFO,
            "anny model %s %s in %.1f s",
            topology,
            "loaded" if cached else "built",
            self.build_seconds,
        )
        self.topology = topology
        self.version = anny.__version__
        self._torch = torch
        faces = self.model.faces
        if faces.shape[-1] != 3:
            faces = self.model.get_triangular_faces()
        self.faces = faces.detach().cpu().numpy().astype(np.int64)  # [F, 3]
        self.bone_index = {label: i for i, label in enumerate(self.model.bone_labels)}
        self.n_vertices = int(self.model.template_vertices.shape[0])
        self._collisions = None

    def torch_threads(self, n: int | None) -> int:
        """Set torch's intra-op threads to ``n`` (``None``: leave them); return the old count."""
        old = self._torch.get_num_threads()
        if n is not None:
            self._torch.set_num_threads(n)
        return old

    # -- subjects --------------------------------------------------------------------------

    def sample_subject(
        self, index: int, seed: int, min_age: float = 18.0, max_age: float = 70.0
    ) -> Subject:
        """Draw one adult from anny's ``SimpleShapeDistribution``.

        Sexes alternate with the index (even: male, gender in [0, 0.1]; odd: female, in
        [0.9, 1]) so every split holds both; the morphological age is uniform in
        ``[min_age, max_age]``; height, weight, muscle and proportions follow anny's
        age- and sex-conditional distributions.

        Args:
            index: subject index (its seed derives from ``seed`` and ``index`` only).
            seed: dataset seed.
            min_age: youngest morphological age (years).
            max_age: oldest morphological age (years).
        """
        from anny.shape_distribution import SimpleShapeDistribution

        torch = self._torch
        dtype = self.model.dtype
        torch_seed = int(np.random.SeedSequence([seed, 1, index]).generate_state(1)[0])
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(torch_seed)
            low, high = (0.0, 0.1) if index % 2 == 0 else (0.9, 1.0)
            dist = SimpleShapeDistribution(
                self.model,
                morphological_age_distribution=torch.distributions.Uniform(
                    torch.tensor(float(min_age), dtype=dtype),
                    torch.tensor(float(max_age), dtype=dtype),
                ),
                gender_distribution=torch.distributions.Uniform(
                    torch.tensor(low, dtype=dtype), torch.tensor(high, dtype=dtype)
                ),
            )
            age, params = dist.sample(1)
        phenotype = {k: float(params[k][0]) for k in PHENOTYPE_KEYS}
        return Subject(index, phenotype, float(age[0]))

    # -- posing ----------------------------------------------------------------------------

    def _phenotype_kwargs(self, phenotype: Mapping[str, float]) -> dict:
        torch = self._torch
        return {
            k: torch.tensor([float(phenotype[k])], dtype=self.model.dtype) for k in PHENOTYPE_KEYS
        }

    def rest_heads(self, phenotype: Mapping[str, float]) -> dict[str, np.ndarray]:
        """Rest position ``[3]`` of the bone heads that ``poses.bone_rotations`` needs."""
        torch = self._torch
        with torch.no_grad():
            out = self.model(phenotype_kwargs=self._phenotype_kwargs(phenotype))
        heads = out["rest_bone_heads"][0].cpu().numpy().astype(np.float64)  # [J, 3]
        labels = [f"{b}.{s}" for b in SIDE_BONES for s in ("L", "R")]
        return {label: heads[self.bone_index[label]] for label in labels}

    def posed_vertices(
        self, phenotype: Mapping[str, float], rotations: Mapping[str, np.ndarray]
    ) -> np.ndarray:
        """Vertices ``[V, 3]`` (float64, metres) of a subject in a pose.

        Args:
            phenotype: the subject's ``PHENOTYPE_KEYS``.
            rotations: bone label -> ``[3, 3]`` rest-frame rotation (``poses.bone_rotations``).
        """
        torch = self._torch
        n_bones = len(self.model.bone_labels)
        deltas = torch.eye(4, dtype=self.model.dtype).repeat(1, n_bones, 1, 1)  # [1, J, 4, 4]
        for label, rot in rotations.items():
            if label not in self.bone_index:
                raise KeyError(f"anny's skeleton has no bone {label!r}")
            deltas[0, self.bone_index[label], :3, :3] = torch.as_tensor(rot, dtype=self.model.dtype)
        with torch.no_grad():
            out = self.model(
                pose_parameters=deltas, phenotype_kwargs=self._phenotype_kwargs(phenotype)
            )
        return out["vertices"][0].cpu().numpy().astype(np.float64)

    def self_intersections(self, verts: np.ndarray) -> int:
        """Number of faces that cross a face of another body part (anny's
        ``SelfInterpenetrationModule``: faces sharing a bone are not tested against each other).

        Args:
            verts: ``[V, 3]`` posed vertices.
        """
        torch = self._torch
        if self._collisions is None:
            from anny.utils.collision import SelfInterpenetrationModule

            self._collisions = SelfInterpenetrationModule(self.model)
        colliding = self._collisions.detect_self_intersections(
            torch.as_tensor(verts, dtype=self.model.dtype)
        )
        return int((colliding >= 0).sum())


@functools.lru_cache(maxsize=2)
def load_body_model(topology: str = "notoes", cache_dir: str | None = None) -> BodyModel:
    """The process-wide ``BodyModel`` of a topology (built on the first call only)."""
    return BodyModel(topology, None if cache_dir is None else Path(cache_dir))
