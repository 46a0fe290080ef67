"""Datasets on disk: layout, splits, preprocessed shape sets and the pair loaders.

``ShapePairDataModule`` (:mod:`.datamodule`) serves pairs of ``ShapeSet`` shapes
(:mod:`.shapeset`); the embedded human-bodies generator (:mod:`.humans`) and the ``dist/*.mat``
writer (:mod:`.geodesics`) are subpackages with their own ``python -m`` commands.
"""
