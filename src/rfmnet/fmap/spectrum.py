"""``Spectrum``: one shape's eigenbasis, eigenvalues and vertex areas, as torch tensors.

Every functional-map layer, refinement and loss that reads more than one of these per shape
takes one :class:`Spectrum` per shape (``spec_x`` for the source M, ``spec_y`` for the target N)
instead of six loose tensors. A function that reads a single field (the eigenvectors of a
nearest-neighbour search, the eigenvalues of a filter) keeps taking that tensor.

>>> spec_x = Spectrum.from_shape_tensors(batch["x"])   # a rfmnet.data.pairs.shape_tensors dict
>>> spec_x.truncate(30).project(feat_x).shape          # [30, q]: Phi^T A feat_x

Notation (SPEC "Notation"): ``V`` vertices, ``k`` eigenpairs, eigenvectors mass-orthonormal
(``Phi^T A Phi = I``, ``A = diag(mass)``), eigenvalues ascending. A spectrum is unbatched
(``evecs [V, k]``, ``evals [k]``, ``mass [V]``) or batched (``[B, V, k]``, ``[B, k]``,
``[B, V]``), like the other arguments of the function it is passed to.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import torch

from rfmnet.errors import ShapeError
from rfmnet.fmap.spectral import spectral_project

SHAPE_KEYS = ("evecs", "evals", "mass")  # the keys of a shape_tensors dict that a Spectrum reads


@dataclass(frozen=True, eq=False)
class Spectrum:
    """A shape's truncated Laplace-Beltrami eigenbasis (torch in, torch out).

    Attributes:
        evecs: ``[V, k]`` or ``[B, V, k]`` mass-orthonormal eigenvectors ``Phi``.
        evals: ``[k]`` or ``[B, k]`` eigenvalues, ascending.
        mass: ``[V]`` or ``[B, V]`` lumped vertex areas (the diagonal of ``A``).

    Raises:
        ShapeError: at construction, when the three do not describe one shape (ranks, vertex
            counts, numbers of eigenpairs or batch sizes disagree).
    """

    evecs: torch.Tensor
    evals: torch.Tensor
    mass: torch.Tensor

    def __post_init__(self) -> None:
        shapes = (
            f"evecs {tuple(self.evecs.shape)}, evals {tuple(self.evals.shape)}, "
            f"mass {tuple(self.mass.shape)}"
        )
        if self.evecs.ndim not in (2, 3):
            raise ShapeError(f"Spectrum evecs must be [V, k] or [B, V, k]; got {shapes}")
        if self.evals.ndim != self.evecs.ndim - 1 or self.mass.ndim != self.evecs.ndim - 1:
            raise ShapeError(
                f"Spectrum needs evals [k] and mass [V] for evecs [V, k] (one more leading "
                f"batch axis on all three when batched); got {shapes}"
            )
        if self.mass.shape[-1] != self.evecs.shape[-2]:
            raise ShapeError(
                f"Spectrum evecs has {self.evecs.shape[-2]} rows but mass has "
                f"{self.mass.shape[-1]} entries ({shapes}); pass the vertex areas of the shape "
                "the eigenvectors belong to"
            )
        if self.evals.shape[-1] != self.evecs.shape[-1]:
            raise ShapeError(
                f"Spectrum has {self.evecs.shape[-1]} eigenvectors but {self.evals.shape[-1]} "
                f"eigenvalues ({shapes}); truncate both to the same k"
            )
        if self.batched and not (self.evecs.shape[0] == self.evals.shape[0] == self.mass.shape[0]):
            raise ShapeError(f"Spectrum evecs, evals and mass have different batch sizes: {shapes}")

    # ------------------------------------------------------------------ sizes
    @property
    def k(self) -> int:
        """Number of eigenpairs."""
        return self.evecs.shape[-1]

    @property
    def n_verts(self) -> int:
        """Number of vertices ``V``."""
        return self.evecs.shape[-2]

    @property
    def batched(self) -> bool:
        """Whether the tensors carry a leading batch axis."""
        return self.evecs.ndim == 3

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_shape_tensors(cls, d: Mapping) -> Spectrum:
        """The spectrum of a shape's tensors (:func:`rfmnet.data.pairs.shape_tensors`, or a batch
        of them): the entries ``evecs``, ``evals`` and ``mass``, as they are.

        Raises:
            ShapeError: an entry is missing, or the entries do not describe one shape.
        """
        missing = [key for key in SHAPE_KEYS if d.get(key) is None]
        if missing:
            name = d.get("name", "the shape")
            raise ShapeError(
                f"{name}: the shape's tensors lack {', '.join(missing)} (have "
                f"{', '.join(sorted(map(str, d)))}); build them with "
                "rfmnet.data.pairs.shape_tensors"
            )
        return cls(evecs=d["evecs"], evals=d["evals"], mass=d["mass"])

    # ------------------------------------------------------------------ derived spectra
    def truncate(self, k: int) -> Spectrum:
        """The first ``k`` eigenpairs (views of the tensors; ``mass`` is the same tensor).

        Raises:
            ShapeError: ``k < 1`` or more eigenpairs than this spectrum has.
        """
        k = int(k)
        if not 1 <= k <= self.k:
            raise ShapeError(
                f"cannot truncate a spectrum of {self.k} eigenpairs to k = {k}; use "
                f"1 <= k <= {self.k} or precompute more eigenpairs"
            )
        return Spectrum(self.evecs[..., :k], self.evals[..., :k], self.mass)

    def to(self, *args, **kwargs) -> Spectrum:
        """The spectrum moved / cast like :meth:`torch.Tensor.to` (``device``, ``dtype``)."""
        return Spectrum(
            self.evecs.to(*args, **kwargs),
            self.evals.to(*args, **kwargs),
            self.mass.to(*args, **kwargs),
        )

    def lift(self, batched: bool, name: str = "spectrum") -> Spectrum:
        """This spectrum with a leading batch axis, for a function that works on batches
        internally (see :mod:`rfmnet.batching`): as is when it has one, a batch of one when not.

        Args:
            batched: whether the function's other arguments are batched.
            name: the argument's name, for the error message.

        Raises:
            ShapeError: the spectrum is batched and the other arguments are not, or the reverse.
        """
        if self.batched != batched:
            has, others = ("has a", "have none") if self.batched else ("has no", "have one")
            raise ShapeError(
                f"{name} {has} batch axis (evecs {tuple(self.evecs.shape)}) but the other "
                f"arguments {others}; pass all arguments with a leading batch axis or none of them"
            )
        if batched:
            return self
        return Spectrum(self.evecs.unsqueeze(0), self.evals.unsqueeze(0), self.mass.unsqueeze(0))

    # ------------------------------------------------------------------ projections
    def project(self, f: torch.Tensor) -> torch.Tensor:
        """Spectral coefficients ``pinv(Phi) f = Phi^T A f`` of vertex functions.

        Args:
            f: ``[V, q]`` (``[B, V, q]`` for a batched spectrum) functions on the vertices.

        Returns:
            ``[k, q]`` (or ``[B, k, q]``) coefficients.
        """
        return spectral_project(f, self.evecs, self.mass)
