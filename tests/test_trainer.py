"""The training run: run-dir contents, reproducibility, resume, Ctrl-C, broken rewards."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from vinci_cli.errors import InputError, PluginError
from vinci_cli.model.store import load_model
from vinci_cli.rl.config import RunConfig, TrainConfig, file_layer, flag_layer, resolve
from vinci_cli.rl.ddpg import DDPGConfig
from vinci_cli.rl.env import SketchEnvConfig
from vinci_cli.rl.trainer import METRICS_COLUMNS, load_agent, train

# encoder "none": observation = previous stroke only, no model needed (fast)
TINY = RunConfig(
    env=SketchEnvConfig(reward="black-pixels", max_strokes=12, encoder="none"),
    ddpg=DDPGConfig(dec_rnn_size=16, num_mixture=3),
    train=TrainConfig(episodes=3, seed=5, device="cpu", threads=1, checkpoint_every=1,
                      batch_size=8, learning_starts=8, eval_every=2),
)


def tiny(**train_fields) -> RunConfig:
    return TINY.replace("train", **train_fields)

BROKEN = '''
class Flaky:
    """Scores ink, then breaks after a few calls."""

    def __init__(self, after: int = 20) -> None:
        self.after, self.calls = after, 0

    def __call__(self, sketch) -> float:
        self.calls += 1
        if self.calls > self.after:
            raise RuntimeError("sensor unplugged")
        return 0.0
'''


def _rows(run: Path) -> list[dict[str, str]]:
    with (run / "metrics.csv").open() as fh:
        return list(csv.DictReader(fh))


def test_run_dir_contents(tmp_path: Path) -> None:
    seen = []
    summary = train(TINY, tmp_path / "run", seen.append)
    run = tmp_path / "run"
    for name in ("config.json", "metrics.csv", "summary.json", "reward_curve.png",
                 "sketch.svg", "sketch.png", "checkpoint.json"):
        assert (run / name).is_file(), name
    assert len(list(run.glob("checkpoint-*.safetensors"))) == 1
    with (run / "metrics.csv").open() as fh:
        assert next(csv.reader(fh)) == list(METRICS_COLUMNS)
    rows = _rows(run)
    assert [int(r["episode"]) for r in rows] == [1, 2, 3]
    assert all(int(r["steps"]) == 12 for r in rows)
    assert rows[0]["actor_loss"] != ""  # updates began in episode 1 (learning_starts 8)
    s = json.loads((run / "summary.json").read_text())
    assert set(s) >= {"reward", "episodes", "final_reward", "best_reward", "eval_reward",
                      "final_eval_reward", "best_eval_episode", "updates"}
    assert s["episodes"] == 3 and s["reward"] == "black-pixels"
    assert s["final_reward"] == pytest.approx(float(rows[-1]["final_reward"]), abs=1e-5)
    assert s["best_reward"] == pytest.approx(max(float(r["final_reward"]) for r in rows), abs=1e-5)
    assert -1.0 <= s["eval_reward"] <= 1.0
    assert summary.eval_reward == s["eval_reward"]
    # evaluations at episodes 2 and 3 (the last); the best one is kept
    evals = [float(r["eval_reward"]) for r in rows if r["eval_reward"]]
    assert len(evals) == 2 and s["eval_reward"] == pytest.approx(max(evals), abs=1e-5)
    assert s["final_eval_reward"] == pytest.approx(evals[-1], abs=1e-5)
    assert (run / "best.safetensors").is_file()
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["format_version"] == 2 and cfg["ddpg"]["actor_lr"] == TINY.ddpg.actor_lr
    # every env value in effect is written out, so the run outlives a change of defaults
    assert cfg["env"]["snap"] is False and cfg["env"]["reward_mode"] == "score"
    assert cfg["env"]["border"] == 50 and cfg["env"]["reward"] == "black-pixels"
    assert cfg["ddpg"]["tau"] == 0.01 and cfg["obs_dim"] == 5
    assert set(cfg["sources"]) >= {"env.reward", "ddpg.tau", "train.episodes"}
    assert [st.episode for st in seen] == [1, 2, 3]
    assert seen[-1].best_reward == pytest.approx(s["best_reward"])


def test_same_seed_repeats_bit_for_bit(tmp_path: Path) -> None:
    from safetensors.torch import load_file

    def run(name: str, seed: int) -> tuple[list[tuple[str, ...]], dict[str, torch.Tensor]]:
        train(tiny(seed=seed), tmp_path / name)
        rows = [tuple(r[c] for c in METRICS_COLUMNS if c != "wall_s")
                for r in _rows(tmp_path / name)]
        (weights,) = (tmp_path / name).glob("checkpoint-*.safetensors")
        return rows, load_file(weights)

    a, b, c = run("a", 5), run("b", 5), run("c", 6)
    assert a[0] == b[0]
    assert all(torch.equal(a[1][k], b[1][k]) for k in a[1])
    assert a[0] != c[0]


def test_interrupt_saves_a_checkpoint_and_resume_continues(tmp_path: Path) -> None:
    run = tmp_path / "run"
    cfg = tiny(episodes=4, checkpoint_every=10)

    def stop_after_two(st) -> None:
        if st.episode == 2:
            raise KeyboardInterrupt

    summary = train(cfg, run, stop_after_two)
    assert summary.interrupted and summary.episodes == 2
    state = json.loads((run / "checkpoint.json").read_text())
    assert state["episode"] == 2 and state["total_steps"] == 24
    assert json.loads((run / "summary.json").read_text())["interrupted"] is True
    resumed = train(cfg, run, resume=True)
    assert not resumed.interrupted and resumed.episodes == 4
    assert [int(r["episode"]) for r in _rows(run)] == [1, 2, 3, 4]
    assert json.loads((run / "checkpoint.json").read_text())["total_steps"] == 48
    assert (run / "sketch.png").is_file()


def test_interrupted_and_resumed_run_equals_an_uninterrupted_one(tmp_path: Path) -> None:
    from safetensors.torch import load_file

    cfg = tiny(episodes=4, checkpoint_every=10)

    def stop_after_two(st) -> None:
        if st.episode == 2:
            raise KeyboardInterrupt

    train(cfg, tmp_path / "whole")
    train(cfg, tmp_path / "split", stop_after_two)
    assert len(list((tmp_path / "split").glob("replay-2.npz"))) == 1
    train(cfg, tmp_path / "split", resume=True)
    assert not list((tmp_path / "split").glob("replay-2.npz"))  # superseded by the last one

    def rows(run: Path) -> list[tuple[str, ...]]:
        return [tuple(r[c] for c in METRICS_COLUMNS if c != "wall_s") for r in _rows(run)]

    assert rows(tmp_path / "split") == rows(tmp_path / "whole")
    (a,) = (tmp_path / "whole").glob("checkpoint-*.safetensors")
    (b,) = (tmp_path / "split").glob("checkpoint-*.safetensors")
    wa, wb = load_file(a), load_file(b)
    assert all(torch.equal(wa[k], wb[k]) for k in wa)


def test_replay_buffer_state_round_trips_and_shrinks_to_a_smaller_capacity() -> None:
    from vinci_cli.rl.replay import ReplayBuffer

    buf = ReplayBuffer(5, 2, 5, np.random.default_rng(0), 2)
    for i in range(7):  # wraps: holds transitions 2..6, pos 2
        buf.add(np.full(2, i), np.zeros(5), float(i), np.zeros(2), False)
    same = ReplayBuffer(5, 2, 5, np.random.default_rng(0), 2)
    same.load_state_arrays(buf.state_arrays())
    assert same.pos == buf.pos == 2 and list(same.reward) == list(buf.reward)
    small = ReplayBuffer(3, 2, 5, np.random.default_rng(0), 2)
    small.load_state_arrays(buf.state_arrays())
    assert list(small.reward) == [4.0, 5.0, 6.0] and len(small) == 3 and small.pos == 0


def test_resume_drops_rows_after_the_checkpoint(tmp_path: Path) -> None:
    run = tmp_path / "run"
    train(tiny(checkpoint_every=2), run)
    # pretend a crash after the episode-2 checkpoint: episode 3's row exists, state says 2
    state = json.loads((run / "checkpoint.json").read_text())
    state["episode"] = 2
    (run / "checkpoint.json").write_text(json.dumps(state))
    train(tiny(episodes=4), run, resume=True)
    assert [int(r["episode"]) for r in _rows(run)] == [1, 2, 3, 4]


def test_broken_reward_mid_run_keeps_the_run_dir(tmp_path: Path) -> None:
    plugin = tmp_path / "flaky.py"
    plugin.write_text(BROKEN)
    spec = f"{plugin}:Flaky"
    cfg = tiny(episodes=5, eval_every=10).replace("env", reward=spec,
                                                   reward_options={"after": "30"})
    run = tmp_path / "run"
    with pytest.raises(PluginError) as err:
        train(cfg, run)
    assert "sensor unplugged" in str(err.value) and "flaky" in str(err.value).lower()
    assert "\n" not in str(err.value)
    rows = _rows(run)
    assert len(rows) == 2  # 24 reward calls done; the 31st (episode 3) raised
    assert (run / "config.json").is_file()
    state = json.loads((run / "checkpoint.json").read_text())
    assert state["episode"] == 2
    assert json.loads((run / "summary.json").read_text())["failed"] is True


def test_unknown_reward_is_an_input_error_before_any_file(tmp_path: Path) -> None:
    with pytest.raises(InputError):
        train(TINY.replace("env", reward="no-such-reward"), tmp_path / "r")
    assert not (tmp_path / "r").exists()


def test_refuses_to_overwrite_a_run(tmp_path: Path) -> None:
    train(tiny(episodes=1), tmp_path / "r")
    with pytest.raises(InputError, match="already holds a run"):
        train(tiny(episodes=1), tmp_path / "r")


def test_load_agent_rollout_and_obs_mismatch(tmp_path: Path) -> None:
    from vinci_cli.model.sketch_rnn import SketchRNN, SketchRNNConfig

    train(TINY, tmp_path / "run")
    agent = load_agent(tmp_path / "run")
    strokes = agent.rollout(seed=0)
    assert strokes.ndim == 2 and strokes.shape[1] == 3 and len(strokes) == 12
    assert np.array_equal(strokes, agent.rollout(seed=1))  # greedy: deterministic
    seed = np.array([[10.0, 0.0, 0.0], [0.0, 10.0, 1.0]], np.float32)
    cont = agent.rollout(seed_strokes=seed)
    assert np.allclose(cont[:2], seed) and len(cont) == 14
    noisy = agent.rollout(greedy=False, seed=3)
    assert not np.array_equal(noisy, strokes)
    model = SketchRNN(SketchRNNConfig(enc_rnn_size=8, dec_rnn_size=8, z_size=4,
                                      num_mixture=2))
    env = agent.make_env(encoder="streaming", model=model)
    with pytest.raises(InputError, match=r"size 5.*gives 9"):
        agent.rollout(env=env)


def test_load_agent_bad_dir(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="does not exist"):
        load_agent(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match=r"config\.json"):
        load_agent(tmp_path / "empty")


def test_toml_config_and_precedence(tmp_path: Path) -> None:
    f = tmp_path / "c.toml"
    f.write_text('[train]\nepisodes = 7\n[ddpg]\nactor_lr = 0.01\ntau = 0.05\n'
                 '[env]\nreward = "pixels"\nreward_options = {n_ref = 100}\n')
    cfg = resolve([file_layer(f)])
    assert cfg.train.episodes == 7 and cfg.ddpg.actor_lr == 0.01 and cfg.ddpg.tau == 0.05
    assert dict(cfg.env.reward_options) == {"n_ref": 100}
    assert cfg.sources["ddpg.tau"] == "file" and cfg.sources["ddpg.gamma"] == "default"
    merged = resolve([file_layer(f), flag_layer({"train": {"episodes": 3, "seed": None},
                                                 "ddpg": {"tau": None, "gamma": 0.5}})])
    assert merged.train.episodes == 3 and merged.ddpg.tau == 0.05 and merged.ddpg.gamma == 0.5
    assert merged.train.seed == TrainConfig().seed  # None keeps the default
    assert merged.sources["train.episodes"] == "flag"
    f.write_text("[train]\nepisodes = 2\nlearning_rate = 1\n")
    with pytest.raises(InputError, match=r"learning_rate in .*unknown field of \[train\]"):
        resolve([file_layer(f)])
    f.write_text("episodes = [")
    with pytest.raises(InputError, match="not valid TOML"):
        resolve([file_layer(f)])


def test_reward_preset_sits_between_defaults_and_files(tmp_path: Path) -> None:
    bp = resolve([flag_layer({"env": {"reward": "black-pixels"}})])
    assert bp.env.snap is True and bp.env.reward_mode == "delta"
    assert bp.ddpg.noise_offset_sigma == 0.016 and bp.sources["env.snap"] == "preset"
    px = resolve([flag_layer({"env": {"reward": "pixels"}})])
    assert px.env.snap is False and px.sources["env.snap"] == "default"
    f = tmp_path / "c.toml"
    f.write_text("[env]\nsnap = false\n")
    over = resolve([file_layer(f), flag_layer({"env": {"reward": "black-pixels"}})])
    assert over.env.snap is False and over.sources["env.snap"] == "file"
    assert over.env.reward_mode == "delta"


def test_errors_name_where_a_value_came_from(tmp_path: Path) -> None:
    with pytest.raises(InputError, match=r"^--tau: must be in \(0, 1\]"):
        resolve([flag_layer({"ddpg": {"tau": 2.0}})])
    f = tmp_path / "c.toml"
    f.write_text("[ddpg]\ntau = 2.0\n")
    with pytest.raises(InputError, match=r"^\[ddpg\] tau in .*c\.toml: must be in"):
        resolve([file_layer(f)])
    f.write_text("[train]\nbatch_size = 1.5\n")
    with pytest.raises(InputError, match=r"batch_size in .*: must be an integer, got 1\.5"):
        resolve([file_layer(f)])
    f.write_text("[train]\nthreads = -1\n")
    with pytest.raises(InputError, match=r"threads in .*: must be >= 1"):
        resolve([file_layer(f)])
    with pytest.raises(InputError, match=r"^--max-offset: must be a finite number, got nan"):
        resolve([flag_layer({"env": {"max_offset": float("nan")}})])
    with pytest.raises(InputError, match=r"^--env-opt line_width: must be an integer"):
        resolve([flag_layer({"env": {"line_width": 1.5}})])
    # coupled: an offset noise wider than the largest offset
    with pytest.raises(InputError, match=r"--noise-offset-sigma.*larger than --max-offset"):
        resolve([flag_layer({"ddpg": {"noise_offset_sigma": 1.5},
                             "env": {"max_offset": 4.0}})])
    with pytest.raises(InputError, match=r"--batch-size = 99 is larger than"):
        resolve([flag_layer({"train": {"batch_size": 99, "buffer_size": 50}})])


def test_flat_files_still_load_with_a_deprecation_note(tmp_path: Path) -> None:
    f = tmp_path / "old.toml"
    f.write_text('reward = "black-pixels"\nepisodes = 9\nnoise_offset_sigma = 0.02\n'
                 '[env_options]\nsnap = true\n[ddpg]\ntau = 0.02\n')
    notes: list[str] = []
    cfg = resolve([file_layer(f, notes)])
    assert cfg.train.episodes == 9 and cfg.ddpg.noise_offset_sigma == 0.02
    assert cfg.ddpg.tau == 0.02 and cfg.env.snap is True
    assert len(notes) == 1 and "deprecated" in notes[0]


def test_too_short_a_run_says_so() -> None:
    short = resolve([flag_layer({"train": {"episodes": 1}, "env": {"max_strokes": 10}})])
    assert any("too short to learn" in n for n in short.notes())
    assert not resolve([]).notes()


def test_every_core_on_a_busy_machine_says_so(monkeypatch) -> None:
    from vinci_cli.rl import config as config_mod

    monkeypatch.setattr(config_mod, "_busy", lambda: True)
    assert any("--threads 1" in n for n in resolve([]).notes())
    assert not resolve([flag_layer({"train": {"threads": 1}})]).notes()


def test_noise_decays_to_the_final_sigma() -> None:
    from vinci_cli.rl.noise import noise_sigma_at as _noise_sigma
    from vinci_cli.rl.noise import noise_sigmas

    cfg = DDPGConfig(noise_sigma=0.2, noise_final_sigma=0.0)
    assert _noise_sigma(cfg, 0, 11) == pytest.approx(0.2)
    assert _noise_sigma(cfg, 5, 11) == pytest.approx(0.1)
    assert _noise_sigma(cfg, 10, 11) == pytest.approx(0.0)
    assert _noise_sigma(DDPGConfig(noise_final_sigma=None), 10, 11) == 0.2
    assert math.isfinite(_noise_sigma(cfg, 0, 1))
    # offsets keep their own σ in proportion: the paper's 0.2 px is 0.016 action units
    paper = DDPGConfig(noise_sigma=0.2, noise_offset_sigma=0.016, noise_final_sigma=0.02)
    np.testing.assert_allclose(noise_sigmas(paper), [0.016, 0.016, 0.2, 0.2, 0.2])
    np.testing.assert_allclose(noise_sigmas(paper, _noise_sigma(paper, 10, 11)),
                               [0.0016, 0.0016, 0.02, 0.02, 0.02])
    np.testing.assert_allclose(noise_sigmas(cfg), [0.2] * 5)
    still = DDPGConfig(noise_sigma=0.0, noise_offset_sigma=0.1)
    np.testing.assert_allclose(noise_sigmas(still), [0.1, 0.1, 0, 0, 0])


def test_actor_init_from_a_model_dir(tmp_path: Path) -> None:
    from vinci_cli.model.sketch_rnn import SketchRNN, SketchRNNConfig

    model_dir = tmp_path / "model"
    SketchRNN(SketchRNNConfig(enc_rnn_size=8, dec_rnn_size=16, z_size=4, num_mixture=3,
                              scale_factor=20.0)).save(model_dir)
    base = tiny(episodes=1).replace("env", model=str(model_dir), encoder="streaming")
    ok = base.replace("train", learning_starts=100, actor_init=str(model_dir))
    train(ok, tmp_path / "run")  # no update happens (learning_starts > steps)
    from vinci_cli.model.store import load_model

    model = load_model(str(model_dir))
    actor = load_agent(tmp_path / "run").ddpg.actor
    assert torch.allclose(actor.cell.w_init, model.decoder.init.weight.t())
    assert float(actor.offset_scale) == pytest.approx(20.0 / TINY.env.max_offset)
    bad = ok.replace("ddpg", dec_rnn_size=32)
    with pytest.raises(InputError, match="dec_rnn_size=16"):
        train(bad, tmp_path / "bad")


def test_episodes_start_from_seed_shapes(tmp_path: Path, monkeypatch) -> None:
    from vinci_cli.rl import trainer
    from vinci_cli.sketch.shapes import seed_shape

    cfg = tiny(episodes=3, seed_shapes=("circle", "square"), eval_every=10)
    np.testing.assert_array_equal(cfg.train.episode_seed_strokes(3), seed_shape("square"))
    seen: list[int] = []
    real = trainer.run_episode

    def spy(env, policy, seed, seed_strokes=None, on_step=None):
        seen.append(0 if seed_strokes is None else len(seed_strokes))
        result = real(env, policy, seed, seed_strokes, on_step=on_step)
        if seed_strokes is not None:  # the episode's sketch starts with the seed rows
            np.testing.assert_allclose(result.strokes[: len(seed_strokes), :2],
                                       seed_strokes[:, :2], atol=1e-4)
        return result

    monkeypatch.setattr(trainer, "run_episode", spy)
    train(cfg, tmp_path / "run")
    n_circle, n_square = len(seed_shape("circle")), len(seed_shape("square"))
    # 3 training episodes, the evaluation at the last, the best actor's sketch
    assert seen == [n_circle, n_square, n_circle, n_circle, n_circle]
    saved = json.loads((tmp_path / "run" / "config.json").read_text())
    assert saved["train"]["seed_shapes"] == ["circle", "square"]
    with pytest.raises(InputError, match="circle"):
        tiny(seed_shapes=("no-such-shape",))
    # the best actor's greedy sketch is drawn again at the end: one more seeded episode


def test_cli_train_seed_shape_option(tmp_path: Path, runner) -> None:
    from vinci_cli.cli import app

    bad = runner.invoke(app, ["train", "--seed-shape", "blob", "--episodes", "1",
                              "--run-dir", str(tmp_path / "r")])
    assert bad.exit_code == 2
    assert "blob" in bad.stderr and len(bad.stderr.strip().splitlines()) == 1


def test_anchored_drawer_agent_resumes_exactly(tmp_path: Path) -> None:
    """The creative set-up's parts (drawer-state encoder, head actor from the drawer, actor
    anchor, prior anchor, seed starts) on a cheap reward: split run == whole run."""
    cfg = RunConfig(
        env=SketchEnvConfig(reward="pixels", max_strokes=6, encoder="drawer", max_offset=40.0,
                            prior_weight=0.05),
        ddpg=DDPGConfig(actor="head", dec_rnn_size=load_model("default").config.dec_rnn_size,
                        num_mixture=20, anchor_weight=3.0,
                        offset_l2=0.0),
        train=TrainConfig(episodes=4, seed=2, device="cpu", threads=1, checkpoint_every=10,
                          batch_size=8, learning_starts=8, eval_every=2, actor_init="default",
                          seed_shapes=("blank", "egg@160")),
    )

    def stop_after_two(st) -> None:
        if st.episode == 2:
            raise KeyboardInterrupt

    train(cfg, tmp_path / "whole")
    train(cfg, tmp_path / "split", stop_after_two)
    train(cfg, tmp_path / "split", resume=True)

    def rows(run: Path) -> list[tuple[str, ...]]:
        return [tuple(r[c] for c in METRICS_COLUMNS if c != "wall_s") for r in _rows(run)]

    assert rows(tmp_path / "split") == rows(tmp_path / "whole")
    assert len(rows(tmp_path / "whole")) == 4
