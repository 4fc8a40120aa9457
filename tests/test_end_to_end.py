"""End-to-end runs of the CLI at the paper's sizes.

The ``slow`` tests are the real experiments (``make test-all``); each has a fast twin that CI
runs on every change, through the same command line with a shorter budget.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from vinci_cli.cli import app

CONFIGS = Path(__file__).resolve().parent.parent / "configs"


def _train(runner: CliRunner, run: Path, *extra: str, reward: str = "pixels",
           seed: int = 0) -> dict:
    res = runner.invoke(app, ["train", "--reward", reward, "--seed", str(seed), "--device",
                              "cpu", "--run-dir", str(run), *extra])
    assert res.exit_code == 0, res.stderr
    summary = json.loads((run / "summary.json").read_text())
    assert summary["reward"] == reward
    for name in ("config.json", "metrics.csv", "reward_curve.png", "sketch.svg", "sketch.png"):
        assert (run / name).is_file(), name
    return summary


@pytest.mark.slow
def test_paper_pixels_experiment_reaches_0_9_within_20_episodes(runner, tmp_path):
    summary = _train(runner, tmp_path / "run", "--episodes", "20")
    assert summary["episodes"] == 20
    assert summary["final_reward"] >= 0.9
    assert summary["eval_reward"] >= 0.9


def test_paper_pixels_experiment_fast_twin(runner, tmp_path):
    # Paper-sized networks and the embedded encoder, a two-episode budget.
    summary = _train(runner, tmp_path / "run", "--episodes", "2", "--max-strokes", "12",
                     "--learning-starts", "8", "--batch-size", "8")
    assert summary["episodes"] == 2
    assert -1.0 <= summary["final_reward"] <= 1.0
    res = runner.invoke(app, ["evaluate", str(tmp_path / "run"), "--episodes", "2", "--json"])
    assert res.exit_code == 0, res.stderr
    report = json.loads(res.stdout)
    assert -1.0 <= report["mean"] <= 1.0


@pytest.mark.slow
@pytest.mark.timeout(1800)  # 100 full episodes: 9-12 min here, past the suite's 600 s limit
def test_paper_black_pixels_experiment_reaches_0_9_within_100_episodes(runner, tmp_path):
    # seed 3 scored >= 0.9 in each of its last 22 episodes in docs/paper-results.md (~12 min)
    # exactly as the design card types it: the reward's preset holds the experiment's settings
    summary = _train(runner, tmp_path / "run", reward="black-pixels", seed=3)
    assert summary["episodes"] == 100
    assert summary["final_reward"] >= 0.9
    assert summary["eval_reward"] >= 0.9


def test_paper_black_pixels_experiment_fast_twin(runner, tmp_path):
    summary = _train(runner, tmp_path / "run", "--episodes", "2",
                     "--max-strokes", "12", "--learning-starts", "8", "--batch-size", "8",
                     reward="black-pixels", seed=3)
    assert summary["episodes"] == 2
    assert -1.0 <= summary["final_reward"] <= 1.0
    # the run used the reward's preset on top of the defaults
    cfg = json.loads((tmp_path / "run" / "config.json").read_text())
    assert cfg["env"]["snap"] is True and cfg["env"]["reward_mode"] == "delta"
    assert cfg["ddpg"]["noise_offset_sigma"] == pytest.approx(0.016)
    assert cfg["sources"]["ddpg.noise_offset_sigma"] == "preset"


def _torrance(runner: CliRunner, out: Path, shared: Path, responses: str,
              *extra: str) -> dict:
    bank = out.parent / "bank"
    bank.mkdir()
    for name in ("sheep", "bird", "rabbit"):
        (bank / f"{name}.gen.json").symlink_to(shared / f"{name}.gen.json")
    res = runner.invoke(app, ["torrance", "--model", "default@0.5", "--bank", str(bank),
                              "--responses", responses, "--seed", "1", "-o", str(out), *extra])
    assert res.exit_code == 0, res.stderr
    assert (out / "index.html").is_file()
    return json.loads((out / "scores.json").read_text())


@pytest.mark.slow
def test_torrance_battery_on_the_default_model(runner, tmp_path, shared_models):
    scores = _torrance(runner, tmp_path / "report", shared_models, "3")
    (subject,) = scores["subjects"]
    assert subject["responses"] == 3 * len(scores["items"])
    assert not scores["failures"]


def test_torrance_battery_fast_twin(runner, tmp_path, shared_models):
    scores = _torrance(runner, tmp_path / "report", shared_models, "1",
                       "--item", "construction", "--item", "completion-hook")
    (subject,) = scores["subjects"]
    assert subject["responses"] == 2
    assert {r["item"] for r in scores["responses"]} == {"construction", "completion-hook"}
