"""Published numbers printed beside ours (mean geodesic error x100), per test setting: the
paper's RFMNet rows and its strongest baseline (normalized by the geodesic diameter, as the
paper does) and the best published numbers of later work (normalized by sqrt(area), as the
field does now). ``../shared/SPEC.md`` "Numbers to reproduce" and the issues that set the
targets are the sources."""

from __future__ import annotations

#: ``(row label, normalization, {setting: number})``; a setting is a report column
#: (``FAUST_r``, or ``FAUST_r-on-SCAPE_r`` for train on FAUST_r, test on SCAPE_r)
REFERENCES: tuple[tuple[str, str, dict[str, float]], ...] = (
    (
        "paper: RFMNet",
        "diameter",
        {
            "FAUST_r": 1.0,
            "SCAPE_r": 1.2,
            "FAUST_r-on-SCAPE_r": 1.4,
            "SCAPE_r-on-FAUST_r": 1.0,
            "TOSCA_r": 1.2,
            "SMAL_r": 3.0,
        },
    ),
    (
        "paper: strongest baseline",
        "diameter",
        {
            "FAUST_r": 1.1,  # DeepShells
            "SCAPE_r": 1.9,  # DeepShells
            "FAUST_r-on-SCAPE_r": 2.4,  # WTFMNet
            "TOSCA_r": 2.4,  # WTFMNet
            "SMAL_r": 4.6,  # WTFMNet
        },
    ),
    (
        "best published since",
        "sqrt_area",
        {
            "FAUST_r": 1.36,  # Hybrid + Geo-FA
            "SCAPE_r": 1.75,
            "FAUST_r-on-SCAPE_r": 2.2,  # ULRSSM
            "SCAPE_r-on-FAUST_r": 1.6,  # ULRSSM
        },
    ),
)


def reference_rows(settings: list[str]) -> list[tuple[str, dict[str, float]]]:
    """``(label, {setting: number})`` of the references with a number for any of ``settings``;
    the label says the normalization (``(geodesic diameter)`` / ``(sqrt area)``)."""
    names = {"diameter": "geodesic diameter", "sqrt_area": "sqrt area"}
    out = []
    for label, norm, numbers in REFERENCES:
        found = {s: numbers[s] for s in settings if s in numbers}
        if found:
            out.append((f"{label} ({names[norm]})", found))
    return out
