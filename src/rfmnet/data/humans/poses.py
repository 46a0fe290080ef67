"""Pose families for the anny skeleton: anatomical angles, seeded jitter, joint limits.

anny ships no pose library, so poses are built here from a few anatomical angles (degrees):

- ``root_pitch`` / ``root_roll`` / ``root_yaw``: the whole body (the skeleton root is the
  pelvis), pitch > 0 leans forward, roll > 0 leans to the body's left, yaw > 0 turns left.
- ``spine_flex`` / ``spine_side`` / ``spine_twist`` and ``neck_*``: the same three axes,
  spread evenly over the spine (``spine04``..``spine01``) or the neck and head.
- per side (``_l``, ``_r``): ``arm_elev`` (upper arm from hanging down, 0, to straight up, 180),
  ``arm_azim`` (0 sideways, 90 forward, < 0 backward), ``arm_twist``, ``elbow`` (0 straight),
  ``wrist``, ``hip_flex`` (> 0 swings the thigh forward), ``hip_abd`` (> 0 outward),
  ``hip_twist``, ``knee`` (0 straight), ``ankle`` (> 0 toes up).

Axes of anny's rest frame: +x is the body's left, -y its front, +z up. A pose becomes one rotation
per bone in that rest frame (``bone_rotations``); anny's ``local-ref`` parameterization applies
it about the bone's head and carries it with the parent, which is exactly a rest-frame chain.
Arm and leg angles are measured on the subject's own rest skeleton, so "T-pose" is horizontal
for every body. Right-side angles are computed in the mirrored frame and mirrored back.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

SIDES = ("l", "r")
SIDE_PARAMS = (
    "arm_elev",
    "arm_azim",
    "arm_twist",
    "elbow",
    "wrist",
    "hip_flex",
    "hip_abd",
    "hip_twist",
    "knee",
    "ankle",
)
AXIAL_PARAMS = (
    "root_pitch",
    "root_roll",
    "root_yaw",
    "spine_flex",
    "spine_side",
    "spine_twist",
    "neck_flex",
    "neck_side",
    "neck_twist",
)
PARAMS = AXIAL_PARAMS + tuple(f"{p}_{s}" for p in SIDE_PARAMS for s in SIDES)

#: Anatomical limits (degrees), applied after jitter.
LIMITS: dict[str, tuple[float, float]] = {
    "root_pitch": (-30.0, 60.0),
    "root_roll": (-20.0, 20.0),
    "root_yaw": (-45.0, 45.0),
    "spine_flex": (-20.0, 70.0),
    "spine_side": (-35.0, 35.0),
    "spine_twist": (-45.0, 45.0),
    "neck_flex": (-35.0, 45.0),
    "neck_side": (-30.0, 30.0),
    "neck_twist": (-60.0, 60.0),
    "arm_elev": (0.0, 175.0),
    "arm_azim": (-45.0, 110.0),
    "arm_twist": (-60.0, 60.0),
    "elbow": (0.0, 145.0),
    "wrist": (-45.0, 45.0),
    "hip_flex": (-25.0, 125.0),
    "hip_abd": (-10.0, 50.0),
    "hip_twist": (-30.0, 30.0),
    "knee": (0.0, 140.0),
    "ankle": (-35.0, 40.0),
}

#: Relaxed standing pose; every family starts from it.
NEUTRAL: dict[str, float] = {
    **{p: 0.0 for p in AXIAL_PARAMS},
    **{f"arm_elev_{s}": 30.0 for s in SIDES},
    **{f"arm_azim_{s}": 10.0 for s in SIDES},
    **{f"arm_twist_{s}": 0.0 for s in SIDES},
    **{f"elbow_{s}": 15.0 for s in SIDES},
    **{f"wrist_{s}": 0.0 for s in SIDES},
    **{f"hip_flex_{s}": 0.0 for s in SIDES},
    **{f"hip_abd_{s}": 5.0 for s in SIDES},
    **{f"hip_twist_{s}": 0.0 for s in SIDES},
    **{f"knee_{s}": 3.0 for s in SIDES},
    **{f"ankle_{s}": 0.0 for s in SIDES},
}

#: Small jitter (half-widths, degrees) that every pose gets on top of its family's.
GLOBAL_JITTER: dict[str, float] = {
    "root_yaw": 8.0,
    "spine_flex": 4.0,
    "spine_side": 3.0,
    "spine_twist": 4.0,
    "neck_flex": 8.0,
    "neck_side": 6.0,
    "neck_twist": 12.0,
    **{f"arm_twist_{s}": 10.0 for s in SIDES},
    **{f"wrist_{s}": 15.0 for s in SIDES},
    **{f"hip_twist_{s}": 5.0 for s in SIDES},
    **{f"ankle_{s}": 5.0 for s in SIDES},
}


def _both(**kw: tuple[float, float]) -> dict[str, tuple[float, float]]:
    """The same (center, half-width) on both sides: ``_both(knee=(20, 5))``."""
    return {f"{k}_{s}": v for k, v in kw.items() for s in SIDES}


#: Families: parameter -> (center, half-width) in degrees. Unlisted parameters stay NEUTRAL.
#: Families listed in ``ASYMMETRIC`` are mirrored left/right with probability 1/2.
FAMILIES: dict[str, dict[str, tuple[float, float]]] = {
    "tpose": {
        **_both(arm_elev=(88, 5), arm_azim=(0, 8), elbow=(6, 5), hip_abd=(6, 3), knee=(3, 3)),
    },
    "apose": {
        **_both(arm_elev=(45, 8), arm_azim=(5, 10), elbow=(15, 10), hip_abd=(10, 4)),
    },
    "arms_up": {
        "neck_flex": (-10, 8),
        **_both(arm_elev=(155, 12), arm_azim=(15, 15), elbow=(20, 15), hip_abd=(7, 3)),
    },
    "arms_forward": {
        **_both(arm_elev=(85, 10), arm_azim=(85, 8), elbow=(12, 10), hip_abd=(6, 3)),
    },
    "one_arm_up": {
        "spine_side": (-8, 5),
        "arm_elev_l": (150, 15),
        "arm_azim_l": (20, 15),
        "elbow_l": (20, 15),
        "arm_elev_r": (35, 10),
        "elbow_r": (25, 15),
        **_both(hip_abd=(7, 3)),
    },
    "bend_forward": {
        "root_pitch": (30, 10),
        "spine_flex": (35, 12),
        "neck_flex": (-15, 10),
        **_both(hip_flex=(30, 10), arm_elev=(65, 12), arm_azim=(70, 8), elbow=(15, 10)),
        **_both(hip_abd=(8, 3)),
    },
    "side_bend": {
        "spine_side": (25, 8),
        "arm_elev_r": (150, 12),
        "arm_azim_r": (10, 10),
        "elbow_r": (25, 15),
        "arm_elev_l": (50, 8),
        "arm_azim_l": (15, 8),
        "elbow_l": (15, 10),
        **_both(hip_abd=(9, 3)),
    },
    "twist": {
        "spine_twist": (35, 8),
        "neck_twist": (20, 10),
        **_both(arm_elev=(70, 15), arm_azim=(30, 15), elbow=(40, 20), hip_abd=(8, 3)),
    },
    "squat": {
        "root_pitch": (35, 8),
        "spine_flex": (10, 8),
        "neck_flex": (-20, 8),
        **_both(hip_flex=(110, 8), knee=(115, 12), ankle=(35, 5), hip_abd=(18, 5)),
        **_both(arm_elev=(80, 10), arm_azim=(85, 8), elbow=(15, 10)),
    },
    "lunge": {
        "hip_flex_l": (80, 10),
        "knee_l": (90, 10),
        "hip_flex_r": (-20, 4),
        "knee_r": (25, 15),
        "ankle_r": (15, 5),
        "spine_flex": (5, 5),
        **_both(hip_abd=(8, 3), arm_elev=(35, 10), arm_azim=(20, 15), elbow=(30, 15)),
    },
    "kick": {
        "root_pitch": (-8, 5),
        "hip_flex_l": (75, 12),
        "knee_l": (25, 20),
        "ankle_l": (-20, 10),
        "knee_r": (12, 6),
        **_both(hip_abd=(8, 3), arm_elev=(55, 10), arm_azim=(45, 15), elbow=(70, 20)),
    },
    "walk": {
        "hip_flex_l": (25, 6),
        "knee_l": (15, 10),
        "hip_flex_r": (-15, 5),
        "knee_r": (35, 10),
        "spine_twist": (-8, 4),
        "arm_elev_l": (32, 6),
        "arm_azim_l": (-35, 10),
        "arm_elev_r": (38, 6),
        "arm_azim_r": (60, 15),
        "elbow_l": (20, 10),
        "elbow_r": (35, 10),
        **_both(hip_abd=(5, 2)),
    },
    "guard": {
        "spine_flex": (10, 5),
        "neck_flex": (10, 5),
        "hip_flex_l": (15, 5),
        "hip_flex_r": (-10, 4),
        "arm_twist_l": (-20, 10),
        "arm_twist_r": (-20, 10),
        **_both(arm_elev=(50, 8), arm_azim=(65, 10), elbow=(120, 10), knee=(20, 8)),
        **_both(hip_abd=(12, 4)),
    },
    "sit": {
        "root_pitch": (-5, 5),
        "spine_flex": (10, 8),
        **_both(hip_flex=(90, 8), knee=(90, 10), hip_abd=(12, 5)),
        **_both(arm_elev=(38, 6), arm_azim=(10, 10), elbow=(40, 15)),
    },
    "star": {
        **_both(arm_elev=(125, 12), arm_azim=(0, 10), elbow=(8, 6), hip_abd=(30, 6)),
    },
}
#: Families of the ``scanned`` pose set, added to ``FAMILIES``: the postures people are scanned
#: in (FAUST's and SCAPE's kinds) that the standard set lacks: hands on the body, a crouch, a
#: deep bend, a raised knee, a twisted torso with the hands in front. Hands come near the body
#: but never into it: a pose that self-intersects is re-drawn as any other (``Poser``).
SCANNED_FAMILIES: dict[str, dict[str, tuple[float, float]]] = {
    "hands_on_hips": {
        **_both(arm_elev=(42, 5), arm_azim=(-20, 8), arm_twist=(40, 6), elbow=(95, 8)),
        **_both(hip_abd=(6, 2)),
    },
    "arms_crossed": {
        **_both(arm_elev=(40, 6), arm_azim=(90, 6), arm_twist=(35, 8), elbow=(105, 8)),
        **_both(hip_abd=(6, 2)),
    },
    "hands_on_head": {
        **_both(arm_elev=(130, 8), arm_azim=(15, 8), arm_twist=(30, 8), elbow=(140, 5)),
        **_both(hip_abd=(7, 2)),
    },
    "crouch": {
        "root_pitch": (40, 8),
        "spine_flex": (45, 10),
        "neck_flex": (-25, 8),
        **_both(hip_flex=(115, 8), knee=(125, 8), ankle=(35, 4), hip_abd=(18, 5)),
        **_both(arm_elev=(55, 10), arm_azim=(85, 8), elbow=(35, 15)),
    },
    "touch_toes": {
        "root_pitch": (45, 6),
        "spine_flex": (50, 8),
        "neck_flex": (-10, 8),
        **_both(hip_flex=(45, 6), arm_elev=(85, 8), arm_azim=(90, 6), elbow=(10, 6)),
        **_both(hip_abd=(10, 3), knee=(6, 4)),
    },
    "knee_up": {
        "hip_flex_l": (95, 10),
        "knee_l": (100, 10),
        "knee_r": (5, 4),
        **_both(hip_abd=(7, 3), arm_elev=(45, 10), arm_azim=(20, 10), elbow=(35, 15)),
    },
    "twist_hands_in": {
        "spine_twist": (40, 5),
        "neck_twist": (25, 8),
        "root_yaw": (10, 5),
        **_both(arm_elev=(30, 8), arm_azim=(60, 10), elbow=(95, 15), hip_abd=(8, 3)),
    },
}
#: Every family either pose set draws from.
ALL_FAMILIES = {**FAMILIES, **SCANNED_FAMILIES}
ASYMMETRIC = frozenset(
    {"one_arm_up", "side_bend", "twist", "lunge", "kick", "walk", "guard"}  # standard
    | {"knee_up", "twist_hands_in"}  # scanned
)
#: Order in which training poses cycle through the families (shuffled per seed).
FAMILY_NAMES = tuple(FAMILIES)
#: ``HumansConfig.poses`` -> its families: ``standard`` (every dataset made before the
#: ``scanned`` set, unchanged) or ``scanned`` (the standard families, then the scanned ones).
POSE_SETS: dict[str, tuple[str, ...]] = {
    "standard": FAMILY_NAMES,
    "scanned": FAMILY_NAMES + tuple(SCANNED_FAMILIES),
}


@dataclass(frozen=True)
class Pose:
    """A posture: its family and the full set of anatomical angles (degrees)."""

    family: str
    angles: Mapping[str, float]

    def as_dict(self) -> dict[str, float]:
        """Plain, JSON-ready dict of the angles, rounded to 1e-6 degree."""
        return {k: round(float(self.angles[k]), 6) for k in PARAMS}


def clip_to_limits(angles: Mapping[str, float]) -> dict[str, float]:
    """Clip every angle to ``LIMITS`` (side parameters use their base name's limits)."""
    out = {}
    for key, value in angles.items():
        base = key[:-2] if key[-2:] in ("_l", "_r") else key
        lo, hi = LIMITS[base]
        out[key] = float(np.clip(value, lo, hi))
    return out


_MIRROR_NEGATED = frozenset(
    {"root_roll", "root_yaw", "spine_side", "spine_twist", "neck_side", "neck_twist"}
)


def mirror_angles(angles: Mapping[str, float]) -> dict[str, float]:
    """Swap left and right; negate the angles that change sign under a left/right mirror."""
    out = {}
    for key, value in angles.items():
        if key.endswith("_l"):
            out[key[:-2] + "_r"] = value
        elif key.endswith("_r"):
            out[key[:-2] + "_l"] = value
        elif key in _MIRROR_NEGATED:
            out[key] = -value
        else:
            out[key] = value
    return out


def sample_pose(
    family: str, rng: np.random.Generator, spread: float = 0.0, relax: float = 0.0
) -> Pose:
    """Draw a pose of one family: family centers, uniform jitter, mirroring, joint limits.

    Args:
        family: a key of ``ALL_FAMILIES``.
        rng: random generator (every draw comes from it, in a fixed order).
        spread: degrees added to ``arm_elev`` of arms below horizontal and half of it to
            ``hip_abd``, to move limbs away from the body when a pose self-intersects.
        relax: fraction in [0, 1) by which every angle moves back towards ``NEUTRAL`` (before
            the spread), to soften a pose that self-intersects.

    Returns:
        The pose, clipped to ``LIMITS``.
    """
    if family not in ALL_FAMILIES:
        raise KeyError(f"unknown pose family {family!r}; known: {', '.join(ALL_FAMILIES)}")
    spec = ALL_FAMILIES[family]
    angles = dict(NEUTRAL)
    for key in PARAMS:  # fixed order: the same draws for the same seed
        center, half = spec.get(key, (NEUTRAL[key], 0.0))
        half += GLOBAL_JITTER.get(key, 0.0) * (0.5 if key in spec else 1.0)
        angles[key] = center + rng.uniform(-half, half)
    if family in ASYMMETRIC and rng.uniform() < 0.5:
        angles = mirror_angles(angles)
    if relax:
        angles = {k: NEUTRAL[k] + (1.0 - relax) * (a - NEUTRAL[k]) for k, a in angles.items()}
    if spread:
        for s in SIDES:
            if angles[f"arm_elev_{s}"] < 90:
                angles[f"arm_elev_{s}"] += spread
            angles[f"hip_abd_{s}"] += 0.5 * spread
    return Pose(family, clip_to_limits(angles))


def pose_families(
    n_train: int, n_test: int, rng: np.random.Generator, names: tuple[str, ...] = FAMILY_NAMES
) -> list[str]:
    """Family of every pose index. Training poses cycle through the shuffled families; test
    poses take the families no training pose uses first (so with the 15 standard families, 10
    training and 5 test poses are of different kinds), then reuse the training ones (new draws).

    Args:
        n_train: number of training poses.
        n_test: number of test poses.
        rng: random generator.
        names: the families to draw from (a value of ``POSE_SETS``).

    Returns:
        ``n_train + n_test`` family names.
    """
    order = [names[i] for i in rng.permutation(len(names))]
    train = [order[i % len(order)] for i in range(n_train)]
    unseen = [f for f in order if f not in train]
    seen = list(dict.fromkeys(train))
    test_order = unseen + [seen[i] for i in rng.permutation(len(seen))]
    test = [test_order[i % len(test_order)] for i in range(n_test)]
    return train + test


# ------------------------------------------------------------------------------------------
# Angles -> per-bone rotations on a given rest skeleton.

_MIRROR = np.diag([-1.0, 1.0, 1.0])
_FORWARD = np.array([0.0, -1.0, 0.0])
SPINE_BONES = ("spine04", "spine03", "spine02", "spine01")
NECK_BONES = ("neck01", "neck02", "neck03", "head")
#: Rest-skeleton bone heads that ``bone_rotations`` needs (``.L``/``.R`` for each side).
SIDE_BONES = ("clavicle", "upperarm01", "lowerarm01", "wrist", "upperleg01", "lowerleg01", "foot")


def axis_angle(axis: np.ndarray, degrees: float) -> np.ndarray:
    """Rotation matrix ``[3, 3]`` of ``degrees`` about ``axis`` (right-hand rule)."""
    axis = np.asarray(axis, dtype=np.float64)
    axis = axis / np.linalg.norm(axis)
    t = np.radians(degrees)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(t) * k + (1 - np.cos(t)) * (k @ k)


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Smallest rotation ``[3, 3]`` taking direction ``a`` to direction ``b``."""
    a = a / np.linalg.norm(a)
    b = b / np.linalg.norm(b)
    axis = np.cross(a, b)
    s = np.linalg.norm(axis)
    c = float(np.clip(a @ b, -1.0, 1.0))
    if s < 1e-12:
        if c > 0:
            return np.eye(3)
        perp = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
        return axis_angle(perp, 180.0)
    return axis_angle(axis, np.degrees(np.arctan2(s, c)))


def _euler(flex: float, side: float, twist: float) -> np.ndarray:
    """Flexion about +x (top moves forward), side bend about +y (top to the left), twist
    about +z (front turns to the left), applied in that order."""
    x, y, z = np.eye(3)
    return axis_angle(z, twist) @ axis_angle(y, side) @ axis_angle(x, flex)


def _signed_angle(u: np.ndarray, w: np.ndarray, axis: np.ndarray) -> float:
    """Angle (degrees) from ``u`` to ``w`` about ``axis``, both projected on its normal plane."""
    axis = axis / np.linalg.norm(axis)
    u = u - (u @ axis) * axis
    w = w - (w @ axis) * axis
    return float(np.degrees(np.arctan2(np.cross(u, w) @ axis, u @ w)))


def _side_rotations(a: Mapping[str, float], h: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Left-side rotations from left-side angles ``a`` (unsuffixed keys) and heads ``h``."""
    x = np.array([1.0, 0.0, 0.0])
    y = np.array([0.0, 1.0, 0.0])
    out: dict[str, np.ndarray] = {}
    # Shoulder girdle follows arms raised above the horizontal.
    clav = axis_angle(y, -0.3 * max(a["arm_elev"] - 90.0, 0.0))
    out["clavicle"] = clav
    # Upper arm: smallest rotation from the rest direction to the target, then a twist.
    upper = h["lowerarm01"] - h["upperarm01"]
    fore = h["wrist"] - h["lowerarm01"]
    e, az = np.radians(a["arm_elev"]), np.radians(a["arm_azim"])
    target = np.array([np.sin(e) * np.cos(az), -np.sin(e) * np.sin(az), -np.cos(e)])
    target = clav.T @ target  # the clavicle already turned the arm's frame
    arm = axis_angle(target, a["arm_twist"]) @ rotation_between(upper, target)
    out["upperarm01"] = arm
    # Elbow: about the normal of the rest arm plane (forearm bent towards the front).
    elbow_axis = np.cross(upper, fore)
    if np.linalg.norm(elbow_axis) < 1e-6 * np.linalg.norm(upper) * np.linalg.norm(fore):
        elbow_axis = np.cross(upper, _FORWARD)
    rest_bend = np.degrees(
        np.arccos(np.clip(upper @ fore / np.linalg.norm(upper) / np.linalg.norm(fore), -1, 1))
    )
    out["lowerarm01"] = axis_angle(elbow_axis, a["elbow"] - rest_bend)
    out["wrist"] = axis_angle(elbow_axis, a["wrist"])
    # Hip: abduction (about -y for the left leg), then flexion (about -x), twist about the thigh.
    thigh = h["lowerleg01"] - h["upperleg01"]
    shin = h["foot"] - h["lowerleg01"]
    out["upperleg01"] = (
        axis_angle(x, -a["hip_flex"])
        @ axis_angle(y, -a["hip_abd"])
        @ axis_angle(thigh, a["hip_twist"])
    )
    rest_knee = _signed_angle(thigh, shin, x)  # > 0: shin already rotated backwards
    out["lowerleg01"] = axis_angle(x, a["knee"] - rest_knee)
    out["foot"] = axis_angle(x, -a["ankle"])
    return out


def bone_rotations(
    angles: Mapping[str, float], heads: Mapping[str, np.ndarray]
) -> dict[str, np.ndarray]:
    """Per-bone rotations ``[3, 3]`` in anny's rest frame (``local-ref`` deltas).

    Args:
        angles: every key of ``PARAMS`` (degrees).
        heads: rest position ``[3]`` of ``SIDE_BONES`` heads (``"upperarm01.L"``...), of the
            subject being posed.

    Returns:
        Bone label -> rotation; the root's rotation is under ``"root"``.
    """
    missing = [k for k in PARAMS if k not in angles]
    if missing:
        raise KeyError(f"pose angles lack {missing}")
    out: dict[str, np.ndarray] = {
        "root": _euler(angles["root_pitch"], angles["root_roll"], angles["root_yaw"])
    }
    spine = _euler(*(angles[f"spine_{k}"] / len(SPINE_BONES) for k in ("flex", "side", "twist")))
    neck = _euler(*(angles[f"neck_{k}"] / len(NECK_BONES) for k in ("flex", "side", "twist")))
    out.update({b: spine for b in SPINE_BONES})
    out.update({b: neck for b in NECK_BONES})
    for side, label in (("l", "L"), ("r", "R")):
        a = {p: angles[f"{p}_{side}"] for p in SIDE_PARAMS}
        h = {b: np.asarray(heads[f"{b}.{label}"], dtype=np.float64) for b in SIDE_BONES}
        if side == "r":  # solve in the mirrored (left) frame, mirror the rotations back
            h = {b: _MIRROR @ p for b, p in h.items()}
        rots = _side_rotations(a, h)
        if side == "r":
            rots = {b: _MIRROR @ r @ _MIRROR for b, r in rots.items()}
        out.update({f"{b}.{label}": r for b, r in rots.items()})
    return out
