"""A dataset's ``dist/*.mat`` geodesic matrices: writing and checking them
(``python -m rfmnet.data.geodesics ROOT/NAME``).

* :mod:`.writer` -- full matrices of a dataset folder into ``dist/*.mat`` (``write_dataset``).
* :mod:`.__main__` -- the command line.

The distances themselves (the heat method, the evaluation oracle, the ``.mat`` reader and its
checks) are :mod:`rfmnet.geometry.geodesics`; this package only adds the dataset layout
(:mod:`rfmnet.data.layout`), which geometry does not know.
"""
