"""The battery's judges: the recogniser's verdicts, and `vinci torrance --judge`."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from vinci_cli.creativity.judge import RecogniserJudge, recogniser_verdict
from vinci_cli.creativity.recogniser import NetConfig, Recogniser, RecogniserNet, init_weights
from vinci_cli.seeding import torch_generator
from vinci_cli.sketch.shapes import seed_shape

CLASSES = ("circle", "line", "square")


def _tiny(threshold: float = 0.3) -> Recogniser:
    net = RecogniserNet(NetConfig(size=32, channels=(4, 4, 8, 8), hidden=8), len(CLASSES) + 1)
    init_weights(net, torch_generator(0))
    return Recogniser(net, CLASSES, temperature=1.0, threshold=threshold)


def test_verdict_from_a_probability_row() -> None:
    rec = _tiny(threshold=0.5)
    v = recogniser_verdict(rec, np.array([0.1, 0.6, 0.2, 0.1]))
    assert (v.label, v.index, v.recognised) == ("line", 1, True)
    assert v.margin == pytest.approx(0.4) and v.probs.shape == (3,)
    none = recogniser_verdict(rec, np.array([0.2, 0.1, 0.1, 0.6]))
    assert none.label == "circle" and not none.recognised  # "none" wins: not recognised
    low = recogniser_verdict(rec, np.array([0.45, 0.3, 0.2, 0.05]))
    assert low.label == "circle" and not low.recognised  # below the threshold


def test_recogniser_judge_gives_prefix_verdicts_as_the_whole() -> None:
    rec = _tiny()
    judge = RecogniserJudge(rec, batch=2)
    sketches = [seed_shape("circle"), seed_shape("square"), seed_shape("line")]
    ends = [[5, 10], [], [3]]
    calls = []
    out = judge.verdicts(sketches, ends, on_batch=lambda: calls.append(1))
    assert [len(pre) for _, pre in out] == [2, 0, 1]
    direct = rec.probabilities([sketches[0][:10], sketches[2]])
    assert np.allclose(out[0][1][1].probs, direct[0][:3])
    assert np.allclose(out[2][0].probs, direct[1][:3])
    assert len(calls) == 2  # batches over the three whole responses
    assert judge.describe()["judge"] == "recogniser"


@pytest.mark.shared
def test_torrance_with_a_recogniser_judge(runner, tmp_path: Path, shared_models: Path) -> None:
    from vinci_cli.cli import app

    rec_dir = _tiny().save(tmp_path / "rec")
    out = tmp_path / "rep"
    res = runner.invoke(app, [
        "torrance", "-o", str(out), "--model", f"{shared_models / 'sheep.gen.json'}@0.5",
        "--judge", "recogniser", "--recogniser", str(rec_dir), "--reference", "none",
        "--item", "construction", "-n", "2", "--max-len", "20", "--seed", "1"])
    assert res.exit_code == 0, res.output
    doc = json.loads((out / "scores.json").read_text())
    assert doc["judge"]["judge"] == "recogniser" and doc["judge"]["classes"] == list(CLASSES)
    assert "bank" not in doc
    assert all(r["label"] in CLASSES for r in doc["responses"])
    assert "recogniser" in (out / "index.html").read_text()


def test_judge_options_conflict(runner, tmp_path: Path) -> None:
    from vinci_cli.cli import app

    for args, words in ((["--judge", "oracle"], "--judge"),
                        (["--judge", "recogniser", "--bank", "x"], "--bank goes with"),
                        (["--judge", "bank", "--recogniser", "x"], "--recogniser goes with")):
        res = runner.invoke(app, ["torrance", "-o", str(tmp_path / "r"), "--model", "default",
                                  *args])
        assert res.exit_code == 2 and words in res.stderr, res.output
