"""``dodge annotate``: proposed dodge and attack ranges (issue 15).

The proposals are checked against hand-made annotations: the synthetic
boxer's (known by construction) and the CMU boxing file's.  The floors are
below the measured agreement (docs/annotations.md) so that a regression in
the proposer fails.
"""
from __future__ import annotations

import json

import pytest

from dodge.annotate import ProposeConfig, agreement, propose
from dodge.annotations import load_annotations
from dodge.cli import main
from dodge.motionset import MotionSet, load_motion_set


def test_synthetic_boxer_ranges_are_found(synthetic_set):
    P = propose(synthetic_set)
    agr = agreement(P, synthetic_set.annotations)
    assert agr["attack"]["recall"] >= 0.95 and agr["attack"]["precision"] >= 0.95
    assert agr["dodge"]["recall"] >= 0.6 and agr["dodge"]["precision"] >= 0.9
    assert all(a.grade == "proposed" for a in P)
    # the proposal is a valid annotation file for the same clips: the set builds
    ms = MotionSet.from_clips(synthetic_set.clips, P.to_dict())
    assert ms.annotations.n_dodges == P.n_dodges > 0


def test_stricter_threshold_proposes_fewer(synthetic_set):
    loose = propose(synthetic_set, ProposeConfig(dodge_min_m=0.06))
    strict = propose(synthetic_set, ProposeConfig(dodge_min_m=0.2))
    assert strict.n_dodges < loose.n_dodges


@pytest.mark.realdata
def test_cli_annotate_cmu_boxing_agreement(boxing, tmp_path, capsys):
    files = [str(boxing / f"box-{i}.bvh") for i in (1, 2, 3)]
    out = tmp_path / "proposed.json"
    rc = main(["annotate", *files, "--scale", "0.01", "-o", str(out), "--compare",
               str(boxing / "annotations.json"), "--json"])
    assert rc == 0
    doc = json.loads(capsys.readouterr().out)
    agr = doc["agreement"]
    assert agr["dodge"]["recall"] >= 0.7 and agr["dodge"]["precision"] >= 0.65
    assert agr["attack"]["recall"] >= 0.9 and agr["attack"]["precision"] >= 0.85
    ms = load_motion_set(files, annotations=out, scale=0.01)
    assert ms.annotations.n_dodges == doc["dodges"] > 0
    again = main(["annotate", *files, "--scale", "0.01", "-o", str(out)])
    assert again == 2 and "--force" in capsys.readouterr().err
    ann = load_annotations(out, ms.clips)
    assert "Check every range by eye" in ann.about
