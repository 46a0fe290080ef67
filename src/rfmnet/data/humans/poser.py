"""Posing the subjects in the parent process: the drawn subjects and poses of a config, and a
self-intersection-free pose for every shape (re-drawn with more spread limbs when needed).

Every random draw derives from ``(config.seed, stream, indices)`` through
``numpy.random.SeedSequence`` (:func:`seeded_rng`), never from the order of the work.
"""

from __future__ import annotations

import logging

import numpy as np

from rfmnet.data.humans import poses as P
from rfmnet.data.humans.config import HumansConfig
from rfmnet.errors import ShapeError

logger = logging.getLogger("rfmnet.data.humans.generate")

#: Per retry: degrees of extra limb spread, fraction of the way back to the neutral pose.
_RETRY_SPREAD, _RETRY_RELAX = 5.0, 0.08

# Seed streams: SeedSequence([seed, STREAM, ...indices]) (5: the variants, in generate).
_FAMILIES, _POSE, _RETRY, _VAL_FAMILIES = 2, 3, 4, 6


def seeded_rng(seed: int, *indices: int) -> np.random.Generator:
    """The generator of one random draw: ``SeedSequence([seed, *indices])``."""
    return np.random.default_rng(np.random.SeedSequence([seed, *indices]))


def shape_name(subject: int, pose: int) -> str:
    """``s03_p07``."""
    return f"s{subject:02d}_p{pose:02d}"


def split_names(config: HumansConfig) -> tuple[list[str], list[str]]:
    """Names of the training and test shapes (training subjects x training poses, test
    subjects x test poses)."""
    n_s, n_p = config.n_train_subjects, config.n_train_poses
    test_s = range(n_s, n_s + config.n_test_subjects)
    test_p = range(n_p, n_p + config.n_test_poses)
    train = [shape_name(s, p) for s in range(n_s) for p in range(n_p)]
    test = [shape_name(s, p) for s in test_s for p in test_p]
    return train, test


def val_names(config: HumansConfig) -> list[str]:
    """Names of the validation shapes (validation subjects x validation poses, numbered after
    the test ones); empty when the config has no validation split."""
    s0 = config.n_train_subjects + config.n_test_subjects
    p0 = config.n_train_poses + config.n_test_poses
    return [
        shape_name(s, p) for s in range(s0, config.n_subjects) for p in range(p0, config.n_poses)
    ]


class Poser:
    """Poses subjects in the parent, re-drawing self-intersecting poses."""

    def __init__(self, config: HumansConfig, model) -> None:
        self.config = config
        self.model = model
        self.subjects = [
            model.sample_subject(i, config.seed, *config.age_range(i))
            for i in range(config.n_subjects)
        ]
        names = P.POSE_SETS[config.poses]
        families = P.pose_families(
            config.n_train_poses, config.n_test_poses, seeded_rng(config.seed, _FAMILIES), names
        )
        # validation poses: their own stream (so the training and test poses stay those of
        # generator version 1), families cycled in a shuffled order
        order = seeded_rng(config.seed, _VAL_FAMILIES).permutation(len(names))
        families += [names[order[i % len(order)]] for i in range(config.n_val_poses)]
        self.poses = [
            P.sample_pose(fam, seeded_rng(config.seed, _POSE, j)) for j, fam in enumerate(families)
        ]
        self._heads = {}
        self.rejected = 0

    def heads(self, subject: int) -> dict[str, np.ndarray]:
        if subject not in self._heads:
            self._heads[subject] = self.model.rest_heads(self.subjects[subject].phenotype)
        return self._heads[subject]

    def pose_for(self, subject: int, pose: int, attempt: int) -> P.Pose:
        """The pose actually used: the shared pose first, then re-jittered ones, each softer
        (closer to neutral) and with limbs further from the body than the last."""
        if attempt == 0:
            return self.poses[pose]
        rng = seeded_rng(self.config.seed, _RETRY, subject, pose, attempt)
        return P.sample_pose(
            self.poses[pose].family,
            rng,
            spread=_RETRY_SPREAD * attempt,
            relax=min(_RETRY_RELAX * attempt, 0.9),
        )

    def posed(self, subject: int, pose: int, start: int) -> tuple[int, P.Pose, np.ndarray]:
        """First attempt ``>= start`` whose pose does not self-intersect."""
        for attempt in range(start, self.config.max_attempts):
            chosen = self.pose_for(subject, pose, attempt)
            rots = P.bone_rotations(chosen.angles, self.heads(subject))
            verts = self.model.posed_vertices(self.subjects[subject].phenotype, rots)
            hits = self.model.self_intersections(verts)
            if hits == 0:
                return attempt, chosen, verts
            self.rejected += 1
            logger.debug(
                "%s attempt %d: %d self-intersecting faces",
                shape_name(subject, pose),
                attempt,
                hits,
            )
        raise ShapeError(
            f"{shape_name(subject, pose)}: no self-intersection-free pose in "
            f"{self.config.max_attempts} attempts; raise HumansConfig.max_attempts or change "
            "the seed"
        )
