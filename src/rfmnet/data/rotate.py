"""Rigid rotations of a pair's shapes: a training augmentation for inputs that depend on the
orientation (``xyz``), and turned test shapes that measure how much a model depends on it.

DiffusionNet on ``xyz`` reads the coordinates themselves, so a model trained on upright bodies
facing one way fails on the same bodies turned about the vertical axis
(docs/results/notes/2026-12-24-scans-orientation.md: 2.55 at 0 degrees, 53.8 at 90). HKS, WKS
and SHOT do not change under a rotation.

A rotation acts on the vertices only: :func:`rotate_tensors` turns a training pair's tensors
(the vertices and, for ``xyz``, the features), :func:`turn_shapes` the test shapes. The
Laplacian, its eigenbasis, the mass and the gradient operators of a rotated shape are those of
the shape itself (rotations keep lengths and angles; DiffusionNet's
gradient features do not depend on the tangent frames' choice), so nothing is preprocessed or
cached again. The shapes are centred by preprocessing: they turn about their centre.

:class:`Rotation` is one setting: an axis (``x``, ``y``, ``z``, or ``so3`` for any rotation)
and an angle in degrees, or ``None`` for a random angle (uniform; on ``so3`` a uniform random
rotation) drawn from a seed and a key: the key is ``(pass, item, side)`` in training, so a
resumed run draws the same rotations, and the shape's name at test time, so every model sees a
test shape turned the same way.
"""

from __future__ import annotations

import dataclasses
import zlib

import numpy as np
import torch
from scipy.spatial.transform import Rotation as ScipyRotation

from rfmnet.errors import ConfigError

AXES = ("x", "y", "z", "so3")
_SALT = 0x524F54  # keeps the rotation draws apart from the cloud-twin draws of the same item


def axis_rotation(axis: str, degrees: float) -> np.ndarray:
    """The ``[3, 3]`` rotation by ``degrees`` about coordinate axis ``axis`` (right-handed)."""
    if axis not in AXES[:3]:
        raise ConfigError(f"rotation axis {axis!r}: a fixed angle needs one of x, y, z")
    return ScipyRotation.from_euler(axis, float(degrees), degrees=True).as_matrix()


def random_rotation(axis: str, rng: np.random.Generator) -> np.ndarray:
    """A random ``[3, 3]`` rotation: a uniform angle about ``axis``, or uniform on SO(3)
    (``so3``)."""
    if axis != "so3":
        return axis_rotation(axis, rng.uniform(0.0, 360.0))
    return ScipyRotation.random(random_state=rng).as_matrix()


@dataclasses.dataclass(frozen=True)
class Rotation:
    """A rotation setting (see the module docstring).

    Args:
        axis: ``x`` | ``y`` | ``z`` | ``so3``.
        degrees: a fixed angle about ``axis``; ``None``: a random one per key.
        seed: seed of the random draws.
    """

    axis: str = "z"
    degrees: float | None = None
    seed: int = 0

    def __post_init__(self):
        if self.axis not in AXES:
            raise ConfigError(f"rotation axis {self.axis!r}: use one of {', '.join(AXES)}")
        if self.degrees is not None and self.axis == "so3":
            raise ConfigError("a fixed angle needs an axis (x, y or z), not so3")

    def matrix(self, *key: int) -> np.ndarray:
        """The rotation of ``key`` (fixed angle: the same for every key)."""
        if self.degrees is not None:
            return axis_rotation(self.axis, self.degrees)
        return random_rotation(self.axis, np.random.default_rng([_SALT, self.seed, *key]))

    def of_shape(self, name: str) -> np.ndarray:
        """The rotation of the test shape called ``name``."""
        return self.matrix(zlib.crc32(name.encode()))


def rotate_tensors(t: dict, R: np.ndarray, feature: str) -> dict:
    """A copy of one shape's tensors (:func:`rfmnet.data.pairs.shape_tensors`) turned by ``R``:
    ``verts`` and, for ``feature == "xyz"``, ``feat``; every other entry is shared."""
    out = dict(t)
    Rt = torch.as_tensor(R.T, dtype=t["verts"].dtype)
    out["verts"] = t["verts"] @ Rt
    if feature == "xyz":
        out["feat"] = t["feat"] @ Rt.to(t["feat"].dtype)
    return out


def up_rotation(up: str) -> np.ndarray:
    """The ``[3, 3]`` rotation that turns axis ``up`` (``x``, ``y``, ``z``, ``-x``, ``-y``,
    ``-z``) onto ``+z``, the up axis of the embedded humans (the turn of least angle; ``z``: the
    identity)."""
    turns = {
        "z": ("x", 0.0),
        "-z": ("x", 180.0),
        "y": ("x", 90.0),
        "-y": ("x", -90.0),
        "x": ("y", -90.0),
        "-x": ("y", 90.0),
    }
    key = str(up).lstrip("+")
    if key not in turns:
        raise ConfigError(f"up={up!r}: the axis the shapes stand along, one of x, y, z, -x, -y, -z")
    return axis_rotation(*turns[key])


def turned(shape, R: np.ndarray):
    """A copy of the ``SpectralShape`` ``shape`` with its vertices turned by ``R`` (its operators
    are shared: those of a rigidly moved shape are its own)."""
    return dataclasses.replace(shape, verts=shape.verts @ R.T.astype(shape.verts.dtype))


def turn_shapes(shapes: list, rotation: Rotation) -> None:
    """Replace every ``SpectralShape`` of the list ``shapes`` (in place, the list; the shapes
    themselves are not modified) by a copy turned by the rotation of its name."""
    for i, s in enumerate(shapes):
        shapes[i] = turned(s, rotation.of_shape(s.name))


def augment_rotation(axis: str | None, feature: str, seed: int) -> Rotation | None:
    """The training rotation of ``data.rotate_augment`` (``None``: off).

    Raises:
        ConfigError: an unknown axis, or an input that no rotation changes.
    """
    if axis in (None, False, "none", "null"):
        return None
    if feature != "xyz":
        raise ConfigError(
            f"data.rotate_augment={axis} turns the xyz inputs; the backbone reads {feature!r}, "
            "which a rotation does not change: set data.rotate_augment=null or "
            "backbone.input_features=xyz"
        )
    return Rotation(str(axis), None, int(seed))


def eval_rotation(spec, axis: str = "z", seed: int = 0) -> Rotation | None:
    """The test-shape rotation of ``data.test_rotate``: a number of degrees about ``axis``
    (``data.test_rotate_axis``), ``random`` (each shape its own angle), or ``None`` (off)."""
    if spec in (None, False, "none", "null"):
        return None
    if isinstance(spec, str) and spec == "random":
        return Rotation(str(axis), None, int(seed))
    try:
        degrees = float(spec)
    except (TypeError, ValueError):
        raise ConfigError(
            f"data.test_rotate={spec!r}: give an angle in degrees (e.g. 90), random, or null"
        ) from None
    return Rotation(str(axis), degrees, int(seed))
