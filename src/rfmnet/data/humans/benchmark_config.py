"""What the test split's benchmarks generate: the partial shapes (:class:`PartialConfig`) and the
scan-like point clouds (:class:`ScanConfig`), as plain dataclasses.

They are fields of :class:`rfmnet.data.humans.config.HumansConfig` (``partial`` and ``scan``),
which re-exports every name here; each validates its own settings, and
:func:`check_no_clash` keeps the variants out of their folders.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

from rfmnet.errors import ConfigError

#: Kinds of partial shapes, each written to the folder ``<name>_<kind>``; their full ("null")
#: shapes go to ``<name>_null``.
PARTIAL_KINDS = ("cuts", "holes")
NULL_SUFFIX = "_null"


@dataclass(frozen=True)
class PartialConfig:
    """The partial benchmark, in the SHREC'16 layout (cuts and holes): the test split's, and
    training and validation splits to train and select a partial model on.

    Every test subject gets one full shape, its *null shape*, in one test pose (written to
    ``<name>_null`` as ``sSS``: the subject's id, so that it is a ``_``-separated token of the
    partial shapes' names); every other test pose of that subject gives ``copies`` partial shapes
    of each kind, ``sSS_pPP_cK`` (in ``<name>_cuts`` and ``<name>_holes``), each remeshed from
    its part of the posed template, with the ground truth of every partial vertex on the null
    shape (:mod:`rfmnet.data.humans.partial`). With ``train_copies > 0`` every training and
    every validation subject gets the same: its null shape in its split's first pose, and
    ``train_copies`` partial shapes of each kind in every other pose of its split (listed in
    ``train.txt`` and ``val.txt`` beside the test split's ``test.txt``; the splits share no
    subject and no pose, as the dataset's).

    - ``cuts``: 1 to ``max_planes`` random planes, each keeping one side (the largest connected
      part after each); the part kept covers ``min_fraction`` to ``max_fraction`` of the area.
    - ``holes``: ``min_holes`` to ``max_holes`` geodesic discs removed, each covering
      ``min_hole_area`` to ``max_hole_area`` of the area, apart from each other; what is left
      is one connected piece (a draw that detaches a part, e.g. a hole around a wrist, is drawn
      again).

    Attributes:
        null_pose: which test pose (0: the first) the null shapes wear.
        copies: partial shapes per kind, subject and other test pose (each another draw).
        min_fraction: cuts: smallest area fraction kept.
        max_fraction: cuts: largest area fraction kept.
        max_planes: cuts: most planes per shape.
        min_holes: holes: fewest discs per shape.
        max_holes: holes: most discs per shape.
        min_hole_area: holes: smallest area fraction of a disc.
        max_hole_area: holes: largest area fraction of a disc.
        max_draws: random draws per partial shape before giving up (a draw is cheap: the
            remeshing follows only an accepted one).
        train_copies: partial shapes per kind, subject and other pose of the training and
            validation splits (0: the test split only, what generator version 2 wrote).
    """

    null_pose: int = 0
    copies: int = 2
    min_fraction: float = 0.4
    max_fraction: float = 0.9
    max_planes: int = 2
    min_holes: int = 3
    max_holes: int = 6
    min_hole_area: float = 0.01
    max_hole_area: float = 0.04
    max_draws: int = 100
    train_copies: int = 1

    def copies_of(self, split: str) -> int:
        """Partial shapes per kind, subject and other pose of ``split`` (``test``: ``copies``;
        ``train`` / ``val``: ``train_copies``)."""
        return self.copies if split == "test" else self.train_copies

    def validate(self, n_test_poses: int, n_train_poses: int = 2, n_val_poses: int = 0) -> None:
        """Raise ``ConfigError`` when the settings cannot work (the pose counts: the config's)."""
        if self.train_copies < 0:
            raise ConfigError(f"partial: train_copies={self.train_copies} must be at least 0")
        if self.train_copies and (n_train_poses < 2 or n_val_poses == 1):
            raise ConfigError(
                f"partial: train_copies={self.train_copies} needs at least 2 poses in the "
                f"training split (got {n_train_poses}) and none or at least 2 in the validation "
                f"split (got {n_val_poses}): a null pose and another one; or set train_copies=0 "
                "(the test split only)"
            )
        if n_test_poses < 2 or not 0 <= self.null_pose < n_test_poses:
            raise ConfigError(
                f"partial: null_pose={self.null_pose} must be one of the {n_test_poses} test "
                "poses, and the partial shapes need at least one other (n_test_poses >= 2)"
            )
        if self.copies < 1 or self.max_planes < 1 or self.max_draws < 1:
            raise ConfigError("partial: copies, max_planes and max_draws must be at least 1")
        if not 0 < self.min_fraction < self.max_fraction < 1:
            raise ConfigError(
                f"partial: need 0 < min_fraction < max_fraction < 1, got {self.min_fraction}, "
                f"{self.max_fraction}"
            )
        if not 1 <= self.min_holes <= self.max_holes:
            raise ConfigError(
                f"partial: need 1 <= min_holes <= max_holes, got {self.min_holes}, {self.max_holes}"
            )
        if not 0 < self.min_hole_area <= self.max_hole_area or (
            self.max_holes * self.max_hole_area > 0.5
        ):
            raise ConfigError(
                "partial: need 0 < min_hole_area <= max_hole_area and at most half of the area "
                f"in holes (max_holes * max_hole_area <= 0.5), got {self.min_hole_area}, "
                f"{self.max_hole_area} with max_holes={self.max_holes}"
            )


#: Folders of the scan-like benchmark, ``<name><suffix>``: the scans, the clean meshes on the same
#: pairs (the reference) and the full shapes both map to.
SCAN_SUFFIXES = {"scan": "_scan", "ref": "_scan_ref", "null": "_scan_null"}


@dataclass(frozen=True)
class ScanConfig:
    """The scan-like benchmark of the test split: what a 3D scanner gives of each test shape.

    Every test subject gets a full shape in one test pose (``<name>_scan_null/off/sSS.off``: the
    same mesh as the partial benchmark's null shape, ``<name>_null/off/sSS.off``); every other
    test pose of that subject gives ``copies`` scans ``sSS_pPP_cK`` (``<name>_scan``), each a
    point cloud (an OFF file with no faces) made from the posed template in three steps, each
    with its own seed stream (so that switching one off leaves the other two as they were):

    1. missing patches: ``min_holes`` to ``max_holes`` geodesic discs removed, each of
       ``min_hole_area`` to ``max_hole_area`` of the area (the partial benchmark's holes:
       :func:`rfmnet.data.humans.partial.draw_holes`; apart, one connected piece left). The
       defaults, 2-4 discs of 2.5-3.5 %, remove 5-14 % of the area: the patches a scanner
       misses (occluded or dark regions), not a partial shape. ``max_holes=0``: none.
    2. sampling: ``points`` times the kept area fraction points, uniform with respect to area
       on the kept surface (so the density of ``points`` on the whole body; default the
       dataset's ``target_vertices``, ~5,000), not at the mesh's vertices.
    3. noise: every point moved by an isotropic Gaussian of standard deviation ``noise`` times
       the diagonal of the posed body's bounding box (default 0.005: ~1 cm on a 1.7 m body,
       about half the 5k meshes' edge length; the depth noise of a consumer depth camera at
       1-2 m). ``0``: none.

    The ground truth of a point is exact: its sample point's template face and barycentric
    coordinates name a body point, whose position on the null pose gives its nearest null-shape
    vertex (before the noise: the noise moves the measurement, not the body point).

    The reference (``<name>_scan_ref``) holds, under the same names, the clean full mesh of each
    scan's pose (the dataset's ``<name>/off/sSS_pPP.off``, byte for byte) with the ground truth
    of every vertex on the same null shape: the same pairs, scored on a mesh.

    With ``val_copies > 0`` every validation subject gets the same in the validation poses (its
    null shape in its first validation pose, ``val_copies`` scans of every other one), listed in
    ``val.txt`` beside ``test.txt``: scans to choose a checkpoint or a setting on without the
    test split.

    Attributes:
        null_pose: which test pose (0: the first) the full shapes wear.
        copies: scans per subject and other test pose (each another draw).
        points: points on the whole body (``None``: ``target_vertices``).
        noise: Gaussian noise, standard deviation as a fraction of the bounding-box diagonal.
        min_holes: fewest missing patches per scan.
        max_holes: most missing patches per scan (0: none).
        min_hole_area: smallest area fraction of a patch.
        max_hole_area: largest area fraction of a patch.
        max_draws: random draws of the patches per scan before giving up.
        val_copies: scans per validation subject and other validation pose (0: the test split
            only, what the folders written before this field hold).
    """

    null_pose: int = 0
    copies: int = 2
    points: int | None = None
    noise: float = 0.005
    min_holes: int = 2
    max_holes: int = 4
    min_hole_area: float = 0.025
    max_hole_area: float = 0.035
    max_draws: int = 100
    val_copies: int = 2

    def copies_of(self, split: str) -> int:
        """Scans per subject and other pose of ``split`` (``test``: ``copies``; ``val``:
        ``val_copies``)."""
        return self.copies if split == "test" else self.val_copies

    def validate(self, n_test_poses: int, n_val_poses: int = 0) -> None:
        """Raise ``ConfigError`` when the settings cannot work (the pose counts: the config's)."""
        if self.val_copies < 0:
            raise ConfigError(f"scan: val_copies={self.val_copies} must be at least 0")
        if self.val_copies and n_val_poses == 1:
            raise ConfigError(
                f"scan: val_copies={self.val_copies} needs none or at least 2 poses in the "
                "validation split (a null pose and another one), got 1; or set val_copies=0"
            )
        if n_test_poses < 2 or not 0 <= self.null_pose < n_test_poses:
            raise ConfigError(
                f"scan: null_pose={self.null_pose} must be one of the {n_test_poses} test poses, "
                "and the scans need at least one other (n_test_poses >= 2)"
            )
        if self.copies < 1:
            raise ConfigError(f"scan: copies={self.copies} must be at least 1")
        self.validate_making()

    #: the fields that say how one scan is made from a surface (the rest lay out the benchmark)
    MAKING = ("points", "noise", "min_holes", "max_holes", "min_hole_area", "max_hole_area")

    def validate_making(self) -> None:
        """Raise ``ConfigError`` when a scan cannot be made with these settings (the fields of
        ``MAKING`` and ``max_draws``; :meth:`validate` checks these and the layout)."""
        if self.max_draws < 1:
            raise ConfigError(f"scan: max_draws={self.max_draws} must be at least 1")
        if self.points is not None and self.points < 200:
            raise ConfigError(f"scan: points={self.points} is too low (use at least 200)")
        if not 0 <= self.noise <= 0.05:
            raise ConfigError(
                f"scan: noise={self.noise} must be in [0, 0.05] (a fraction of the bounding-box "
                "diagonal: 0.005 is ~1 cm on a body)"
            )
        if not 0 <= self.min_holes <= self.max_holes:
            raise ConfigError(
                f"scan: need 0 <= min_holes <= max_holes, got {self.min_holes}, {self.max_holes}"
            )
        if self.max_holes > 0 and (
            not 0 < self.min_hole_area <= self.max_hole_area
            or self.max_holes * self.max_hole_area > 0.5
        ):
            raise ConfigError(
                "scan: need 0 < min_hole_area <= max_hole_area and at most half of the area "
                f"in patches (max_holes * max_hole_area <= 0.5), got {self.min_hole_area}, "
                f"{self.max_hole_area} with max_holes={self.max_holes}"
            )


def check_no_clash(suffixes: Iterable[str], reserved: Iterable[str], benchmark: str) -> None:
    """Raise ``ConfigError`` when a variant suffix is one of a benchmark's folder suffixes.

    Args:
        suffixes: the variants' folder suffixes.
        reserved: the benchmark's folder suffixes.
        benchmark: its name in the message (``"partial"``, ``"scan"``).
    """
    clash = set(suffixes) & set(reserved)
    if clash:
        raise ConfigError(
            f"variant suffixes {sorted(clash)} are the {benchmark} benchmark's folders; "
            "rename the variants"
        )
