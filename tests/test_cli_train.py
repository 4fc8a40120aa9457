"""`vinci train` and `vinci evaluate` through the CLI."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from tests.conftest import TINY_TOML
from vinci_cli.cli import app

TOML = TINY_TOML


@pytest.fixture
def config_file(tmp_path: Path) -> Path:
    f = tmp_path / "tiny.toml"
    f.write_text(TOML)
    return f


def _train(runner: CliRunner, args: list[str]):
    return runner.invoke(app, ["train", *args])


def test_train_then_evaluate(runner: CliRunner, tmp_path: Path, config_file: Path) -> None:
    run = tmp_path / "run"
    res = _train(runner, ["--reward", "black-pixels", "--episodes", "2", "--seed", "3",
                          "--run-dir", str(run), "--config", str(config_file),
                          "--tau", "0.05", "--device", "cpu"])
    assert res.exit_code == 0, res.stderr
    assert "trained 2 episodes on black-pixels" in res.stdout
    # not a terminal (a log file): the first line says where the run goes and is followed
    assert res.stdout.splitlines()[0].startswith(
        f"training 2 episodes on black-pixels into {run} (per episode: "
        f"{run / 'metrics.csv'})")
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["sources"]["ddpg.tau"] == "flag" and cfg["sources"]["ddpg.gamma"] == "default"
    assert cfg["ddpg"]["tau"] == 0.05  # CLI
    assert cfg["ddpg"]["dec_rnn_size"] == 16  # TOML
    assert cfg["ddpg"]["gamma"] == 0.99  # dataclass default
    assert cfg["env"]["max_strokes"] == 10 and cfg["train"]["seed"] == 3
    assert cfg["sources"]["env.max_strokes"] == "file" and cfg["sources"]["train.seed"] == "flag"
    # black-pixels' preset, under the file and the flags
    assert cfg["env"]["snap"] is True and cfg["sources"]["env.snap"] == "preset"
    summary = json.loads((run / "summary.json").read_text())
    assert summary["episodes"] == 2

    res = runner.invoke(app, ["evaluate", str(run), "--episodes", "2", "--json"])
    assert res.exit_code == 0, res.stderr
    report = json.loads(res.stdout)
    assert report["episodes"] == 2 and report["policy"] == "greedy"
    assert report["mean_strokes"] == 10
    assert report["min"] <= report["mean"] <= report["max"]
    assert (run / "eval" / "greedy-001.svg").is_file()
    assert (run / "eval" / "greedy-002.png").is_file()

    res = runner.invoke(app, ["evaluate", str(run), "-n", "1", "--random", "-o",
                              str(tmp_path / "rand")])
    assert res.exit_code == 0, res.stderr
    assert "random policy" in res.stdout and "mean strokes" in res.stdout
    assert (tmp_path / "rand" / "random-001.png").is_file()


def test_resume_and_interrupt_message(runner: CliRunner, tmp_path: Path,
                                      config_file: Path, monkeypatch) -> None:
    from vinci_cli.rl import trainer

    run = tmp_path / "run"
    real = trainer.train

    def interrupted(config, run_dir, cb=None, resume=False):
        def stop(st):
            if cb:
                cb(st)
            raise KeyboardInterrupt

        return real(config, run_dir, stop, resume=resume)

    monkeypatch.setattr(trainer, "train", interrupted)
    res = _train(runner, ["--episodes", "3", "--run-dir", str(run), "--config", str(config_file)])
    assert res.exit_code == 130
    assert "--resume" in res.stderr and "Traceback" not in res.stderr
    monkeypatch.setattr(trainer, "train", real)
    res = _train(runner, ["--resume", str(run)])
    assert res.exit_code == 0, res.stderr
    assert json.loads((run / "summary.json").read_text())["episodes"] == 3
    res = _train(runner, ["--resume", str(run), "--tau", "0.5"])
    assert res.exit_code == 2 and "--tau" in res.stderr


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--reward", "no-such-reward"], "no-such-reward"),
        (["--reward-opt", "novalue"], "KEY=VALUE"),
        (["--noise", "pink"], "--noise"),
        (["--tau", "0"], "--tau"),
        (["--resume", "/nonexistent/run"], "/nonexistent/run"),
        (["--config", "/nonexistent.toml"], "no such file"),
    ],
)
def test_bad_input_is_one_line_exit_2(runner: CliRunner, tmp_path: Path, config_file: Path,
                                      args: list[str], needle: str) -> None:
    base = ["--episodes", "1", "--run-dir", str(tmp_path / "r")]
    if "--config" not in args and "--resume" not in args:
        base += ["--config", str(config_file)]
    res = _train(runner, [*args, *base] if "--resume" not in args else args)
    assert res.exit_code == 2, (res.stdout, res.stderr)
    assert needle in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1


def test_env_opt(runner: CliRunner, tmp_path: Path, config_file: Path) -> None:
    run = tmp_path / "run"
    res = _train(runner, ["--episodes", "1", "--run-dir", str(run), "--config", str(config_file),
                          "--env-opt", "end_action=pen", "--env-opt", "min_strokes=3",
                          "--env-opt", "snap=false"])
    assert res.exit_code == 0, res.stderr
    cfg = json.loads((run / "config.json").read_text())
    env = cfg["env"]
    # flags over the file's [env] table over the preset; the rest written out as defaults
    assert {k: env[k] for k in ("end_action", "min_strokes", "encoder", "snap")} == {
        "end_action": "pen", "min_strokes": 3, "encoder": "none", "snap": False}
    assert cfg["sources"]["env.encoder"] == "file" and cfg["sources"]["env.snap"] == "flag"
    from vinci_cli.rl.env import SketchEnvConfig

    assert env["border"] == SketchEnvConfig().border
    res = _train(runner, ["--episodes", "1", "--run-dir", str(tmp_path / "r2"), "--config",
                          str(config_file), "--env-opt", "colour=red"])
    assert res.exit_code == 2 and "--env-opt colour" in res.stderr


def test_resume_never_shrinks_a_run(runner: CliRunner, tmp_path: Path,
                                    config_file: Path) -> None:
    run = tmp_path / "run"
    assert _train(runner, ["--episodes", "2", "--run-dir", str(run), "--config",
                           str(config_file)]).exit_code == 0
    before = {p.name: p.read_bytes() for p in run.iterdir() if p.is_file()}
    res = _train(runner, ["--resume", str(run), "--episodes", "1"])
    assert res.exit_code == 2 and "never shrinks" in res.stderr
    assert {p.name: p.read_bytes() for p in run.iterdir() if p.is_file()} == before


def test_unknown_toml_key(runner: CliRunner, tmp_path: Path) -> None:
    f = tmp_path / "bad.toml"
    f.write_text("[train]\nepisodes = 1\nbatchsize = 3\n")
    res = _train(runner, ["--config", str(f), "--run-dir", str(tmp_path / "r")])
    assert res.exit_code == 2 and "[train] batchsize in" in res.stderr
    f.write_text("episodes = 1\nbatchsize = 3\n")  # the old flat layout
    res = _train(runner, ["--config", str(f), "--run-dir", str(tmp_path / "r")])
    assert res.exit_code == 2 and "batchsize" in res.stderr


def test_broken_plugin_mid_run(runner: CliRunner, tmp_path: Path, config_file: Path) -> None:
    plugin = tmp_path / "late.py"
    plugin.write_text("calls = 0\n\ndef late(sketch):\n    global calls\n    calls += 1\n"
                      "    if calls > 15:\n        raise ValueError('gave up')\n    return 0.5\n")
    run = tmp_path / "run"
    res = _train(runner, ["--reward", f"{plugin}:late", "--episodes", "4", "--run-dir",
                          str(run), "--config", str(config_file)])
    assert res.exit_code == 1
    assert "gave up" in res.stderr and "late" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
    assert (run / "metrics.csv").read_text().count("\n") == 2  # header + episode 1
    assert (run / "checkpoint.json").is_file()


def test_evaluate_bad_run_dir(runner: CliRunner, tmp_path: Path) -> None:
    res = runner.invoke(app, ["evaluate", str(tmp_path / "missing")])
    assert res.exit_code == 2 and "does not exist" in res.stderr


def test_battery_flag_starts_episodes_from_a_blank_page_and_every_figure():
    from vinci_cli.cli.train import _seed_shapes
    from vinci_cli.creativity.items import battery
    from vinci_cli.rl.config import TrainConfig

    shapes = _seed_shapes(["circle"], battery=True)
    assert shapes[:2] == ("circle", "blank")
    assert len(shapes) == 2 + len(battery("B"))
    cfg = TrainConfig(seed_shapes=shapes)
    assert cfg.episode_seed_strokes(1) is None  # the blank page
    item = battery("B")[0]
    import numpy as np

    assert np.array_equal(cfg.episode_seed_strokes(2), item.seed)  # as the test draws it
    assert _seed_shapes(None, battery=False) is None


def test_creative_as_typed_trains_the_anchored_drawer(runner: CliRunner, tmp_path: Path) -> None:
    """`vinci train --reward creative` on a fresh install: the preset's drawer agent (the CI
    twin of configs/creative.toml: 2 short episodes)."""
    run = tmp_path / "creative"
    res = _train(runner, ["--reward", "creative", "--episodes", "2", "--max-strokes", "6",
                          "--seed", "0", "--run-dir", str(run), "--threads", "1"])
    assert res.exit_code == 0, res.stderr
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["env"]["encoder"] == "drawer" and cfg["env"]["prior_weight"] > 0
    assert cfg["ddpg"]["actor"] == "head" and cfg["ddpg"]["anchor_weight"] > 0
    assert cfg["train"]["actor_init"] == "default"
    assert cfg["train"]["seed_shapes"][0] == "blank" and len(cfg["train"]["seed_shapes"]) == 12
    assert cfg["sources"]["env.prior_weight"] == "preset"
    assert cfg["sources"]["env.max_strokes"] == "flag"
    # the agent draws: it loads and continues a seed
    res = runner.invoke(app, ["draw", "--agent", str(run), "--seed-shape", "egg", "-o",
                              str(tmp_path / "egg.json"), "--seed", "1"])
    assert res.exit_code == 0, res.stderr
    drawn = json.loads((tmp_path / "egg.json").read_text())
    assert drawn["n_seed"] > 0


def test_creative_config_file_resolves_as_shipped() -> None:
    """configs/creative.toml runs as it is: it resolves, and says what the preset says."""
    from vinci_cli.creativity.rewards import Creative
    from vinci_cli.rl.config import file_layer, resolve

    path = Path(__file__).resolve().parents[1] / "configs" / "creative.toml"
    cfg = resolve([file_layer(path, [])])
    for section, table in Creative.preset.items():
        for key, value in table.items():
            got = getattr(getattr(cfg, section), key)
            assert got == (tuple(value) if isinstance(value, list) else value), (section, key)
