"""python -m rfmnet.report.families: per-pose-family errors of several evaluations."""

from __future__ import annotations

import json

from rfmnet.report.families import main


def _write(folder, errors):
    folder.mkdir(parents=True)
    lines = ["pair,geo_err,geo_err_median,n_rows"]
    lines += [f"{a}->{b},{e},{e},10" for (a, b), e in errors.items()]
    (folder / "pairs.csv").write_text("\n".join(lines) + "\n")
    return folder


def test_rows_count_pairs_of_each_family_over_the_common_pairs(tmp_path, capsys):
    manifest = tmp_path / "manifest.json"
    poses = [{"id": "p01", "family": "walk"}, {"id": "p02", "family": "guard"}]
    manifest.write_text(json.dumps({"poses": poses}))
    pairs = [("s1_p01", "s2_p02"), ("s2_p02", "s1_p01"), ("s1_p01", "s3_p01"), ("s3_p02", "s2_p02")]
    mesh = _write(tmp_path / "mesh", dict(zip(pairs, [1.0, 2.0, 3.0, 4.0], strict=True)))
    cloud = _write(tmp_path / "cloud", dict(zip(pairs[:3], [20.0, 2.0, 30.0], strict=True)))
    assert main(["mesh=" + str(mesh), f"cloud={cloud}/pairs.csv", "--manifest", str(manifest)]) == 0
    rows = {
        r.split("|")[1].strip(): r.split("|")[2:-1] for r in capsys.readouterr().out.splitlines()
    }
    # only the 3 pairs both evaluations have; walk: all three, guard: the first two
    assert [c.strip() for c in rows["walk"]] == ["3", "2.00 / 2.00 / 0", "17.33 / 20.00 / 2"]
    assert [c.strip() for c in rows["guard"]] == ["2", "1.50 / 1.50 / 0", "11.00 / 11.00 / 1"]
    assert rows["**all**"][0].strip() == "3"
    assert main(["nolabel", "--manifest", str(manifest)]) == 2
    assert main([f"x={tmp_path}", "--manifest", str(manifest)]) == 2  # no pairs.csv there


def test_by_age_groups_pairs_by_their_subjects_age_classes(tmp_path, capsys):
    manifest = tmp_path / "manifest.json"
    subjects = [
        {"id": "s01", "morphological_age": 40.0},
        {"id": "s02", "morphological_age": 7.5},
        {"id": "s03", "morphological_age": 17.9},
    ]
    manifest.write_text(json.dumps({"subjects": subjects, "poses": []}))
    pairs = [("s01_p01", "s02_p01"), ("s02_p01", "s01_p02"), ("s02_p01", "s03_p01")]
    ev = _write(tmp_path / "ev", dict(zip(pairs, [10.0, 20.0, 3.0], strict=True)))
    assert main(["--by", "age", "--manifest", str(manifest), f"tta={ev}"]) == 0
    rows = {
        r.split("|")[1].strip(): r.split("|")[2:-1] for r in capsys.readouterr().out.splitlines()
    }
    assert [c.strip() for c in rows["adult-child"]] == ["2", "15.00 / 15.00 / 1"]  # 10: no fail
    assert [c.strip() for c in rows["child-child"]] == ["1", "3.00 / 3.00 / 0"]  # 17.9: a child
    assert "adult-adult" not in rows
