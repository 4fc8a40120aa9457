"""`vinci sweep`: keys and values checked before anything runs, a tiny grid on local Ray,
a failing trial, Ctrl-C and --resume, and the one-line hint when Ray is missing."""

from __future__ import annotations

import builtins
import csv
import json
from pathlib import Path

import pytest

from vinci_cli.cli import app
from vinci_cli.errors import InputError
from vinci_cli.rl import sweep, sweep_run
from vinci_cli.rl.config import file_layer, flag_layer
from vinci_cli.rl.trainer import load_agent, read_metrics, train

TINY_TOML = """
[env]
encoder = "none"
max_strokes = 8
[ddpg]
dec_rnn_size = 16
num_mixture = 3
[train]
device = "cpu"
batch_size = 4
learning_starts = 4
eval_every = 1
checkpoint_every = 1
"""

FLAKY = '''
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


@pytest.fixture
def tiny_toml(tmp_path: Path) -> Path:
    p = tmp_path / "tiny.toml"
    p.write_text(TINY_TOML)
    return p


def _spec(tiny_toml: Path, grid: list[str], seeds: str = "0-1", episodes: int = 2,
          reward: str | None = None) -> sweep.SweepSpec:
    layers = (file_layer(tiny_toml),
              flag_layer({"env": {"reward": reward}, "train": {"episodes": episodes}}))
    return sweep.SweepSpec(layers, sweep.parse_seeds(seeds),
                           tuple(sweep.parse_grid(g) for g in grid))


def _results(sweep_dir: Path) -> list[dict[str, str]]:
    with (sweep_dir / "results.csv").open() as fh:
        return list(csv.DictReader(fh))


# ---------------------------------------------------------------- checks before Ray


def test_seeds_and_axes_parse() -> None:
    assert sweep.parse_seeds("0-4") == (0, 1, 2, 3, 4)
    assert sweep.parse_seeds("3,1,3") == (3, 1)
    assert sweep.parse_grid("env.snap=true,false").values == (True, False)
    assert sweep.parse_grid("ddpg.tau=0.01,1").values == (0.01, 1.0)
    assert sweep.parse_grid("train.batch_size=8,16").values == (8, 16)
    assert sweep.parse_grid("train.actor_init=none").values == (None,)
    assert sweep.parse_grid("reward.after=3").values == ("3",)
    axis = sweep.parse_sample("ddpg.actor_lr=loguniform:1e-5:1e-3")
    assert (axis.dist, axis.low, axis.high) == ("loguniform", 1e-5, 1e-3)
    for bad in ("-1", "4-2", "a", ""):
        with pytest.raises(InputError, match="--seeds"):
            sweep.parse_seeds(bad)


def test_plan_resolves_every_trial(tiny_toml: Path) -> None:
    trials = sweep.plan(_spec(tiny_toml, ["ddpg.tau=0.01,0.05"]))
    assert [(t.config.ddpg.tau, t.seed) for t in trials] == [
        (0.01, 0), (0.01, 1), (0.05, 0), (0.05, 1)]
    assert all(t.config.train.seed == t.seed and t.config.train.threads == 1 for t in trials)
    assert all(t.config.env.encoder == "none" and t.config.train.episodes == 2 for t in trials)
    assert len({t.name for t in trials}) == 4


def test_random_search_draws_repeat(tiny_toml: Path) -> None:
    spec = sweep.SweepSpec(_spec(tiny_toml, []).layers, (0,), (),
                           (sweep.parse_sample("ddpg.actor_lr=loguniform:1e-5:1e-3"),), 3,
                           "random")
    lrs = [t.config.ddpg.actor_lr for t in sweep.plan(spec)]
    assert lrs == [t.config.ddpg.actor_lr for t in sweep.plan(spec)]
    assert len(set(lrs)) == 3 and all(1e-5 <= x <= 1e-3 for x in lrs)


@pytest.mark.parametrize(("args", "message"), [
    (["--grid", "ddpg.nope=1"], "--grid 'ddpg.nope': not a field of the run configuration"),
    (["--grid", "train.seed=1,2"], "use --seeds"),
    (["--grid", "ddpg.tau=abc"], "--grid ddpg.tau: must be a number, got 'abc'"),
    (["--grid", "ddpg.tau=0.01,-1"], "--grid ddpg.tau: must be in (0, 1]"),
    (["--grid", "env.snap=maybe"], "--grid env.snap: must be true or false"),
    (["--grid", "env.encoder=bogus"], "--grid env.encoder: must be"),
    (["--grid", "reward.nope=1"], "not an option of reward 'black-pixels'"),
    (["--grid", "ddpg.tau"], "expected KEY=V1,V2"),
    (["--sample", "ddpg.tau=normal:0:1", "--search", "random"], "expected KEY=DIST:LOW:HIGH"),
    (["--sample", "ddpg.tau=uniform:0.1:0.2"], "--sample needs --search random"),
    (["--search", "random"], "needs at least one --sample"),
    (["--seeds", "x"], "--seeds 'x'"),
])
def test_bad_keys_and_values_are_one_line_and_run_nothing(runner, tmp_path: Path,
                                                          tiny_toml: Path, args: list[str],
                                                          message: str) -> None:
    pytest.importorskip("ray.tune")
    out = tmp_path / "sw"
    base = ["sweep", "--config", str(tiny_toml), "--run-dir", str(out)]
    if "--seeds" not in args:
        base += ["--seeds", "0-1"]
    res = runner.invoke(app, [*base, *args])
    assert res.exit_code == 2, res.output
    lines = [x for x in res.stderr.splitlines() if x.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:"), res.stderr
    assert message in lines[0]
    assert not out.exists()


def test_without_ray_says_how_to_install(runner, monkeypatch, tmp_path: Path) -> None:
    real = builtins.__import__

    def no_ray(name, *a, **k):
        if name == "ray" or name.startswith("ray."):
            raise ImportError(f"No module named {name!r}")
        return real(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_ray)
    res = runner.invoke(app, ["sweep", "--seeds", "0", "--run-dir", str(tmp_path / "sw")])
    assert res.exit_code == 2
    lines = [x for x in res.stderr.splitlines() if x.strip()]
    assert len(lines) == 1 and "pip install 'vinci[sweep]'" in lines[0], res.stderr
    assert not (tmp_path / "sw").exists()


# ---------------------------------------------------------------- on local Ray


@pytest.fixture
def ray_free():
    """Each sweep starts and stops its own Ray; none may be left running."""
    ray = pytest.importorskip("ray")
    assert not ray.is_initialized()
    yield
    assert not ray.is_initialized(), "the sweep left Ray running"


def test_tiny_grid_locally(runner, ray_free, tmp_path: Path, tiny_toml: Path) -> None:
    out = tmp_path / "sw"
    res = runner.invoke(app, ["sweep", "--config", str(tiny_toml), "--seeds", "0-1",
                              "--grid", "ddpg.tau=0.01,0.05", "--episodes", "2",
                              "--run-dir", str(out)])
    assert res.exit_code == 0, res.output
    assert "4 of 4 trials done" in res.stdout
    rows = _results(out)
    assert len(rows) == 4 and {r["status"] for r in rows} == {"done"}
    values = [float(r["eval_reward"]) for r in rows]
    assert values == sorted(values, reverse=True)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["done"] == 4 and len(summary["settings"]) == 2
    for s in summary["settings"]:
        assert s["seeds"] == 2 and s["finished"] == 2
        assert s["min"] <= s["mean"] <= s["max"] and s["std"] >= 0
        assert s["successes"] == sum(
            float(r["eval_reward"]) >= 0.9 for r in rows if r["setting"] == s["setting"])
    assert (out / "curves.png").stat().st_size > 1000
    # each trial is an ordinary run directory with its resolved config
    trials = sorted((out / "trials").iterdir())
    assert len(trials) == 4
    first = trials[0]
    cfg = json.loads((first / "config.json").read_text())
    assert cfg["env"]["encoder"] == "none" and cfg["train"]["episodes"] == 2
    assert cfg["train"]["threads"] == 1 and cfg["ddpg"]["tau"] in (0.01, 0.05)
    assert load_agent(first).config.train.seed == cfg["train"]["seed"]
    ev = runner.invoke(app, ["evaluate", str(first), "-n", "1", "--json"])
    assert ev.exit_code == 0, ev.output
    # a CPU trial repeats exactly: the same configuration trained here, outside Ray
    again = train(load_agent(first).config, tmp_path / "again")
    assert again.final_reward == pytest.approx(
        json.loads((first / "summary.json").read_text())["final_reward"], abs=1e-6)
    assert [r["final_reward"] for r in read_metrics(tmp_path / "again" / "metrics.csv")] == \
        [r["final_reward"] for r in read_metrics(first / "metrics.csv")]


def test_failing_trial_is_marked_and_the_sweep_goes_on(runner, ray_free, tmp_path: Path,
                                                       tiny_toml: Path) -> None:
    plugin = tmp_path / "flaky.py"
    plugin.write_text(FLAKY)
    out = tmp_path / "sw"
    res = runner.invoke(app, ["sweep", "--config", str(tiny_toml), "--seeds", "0",
                              "--reward", f"{plugin}:Flaky",
                              "--grid", "reward.after=3,100000", "--episodes", "2",
                              "--run-dir", str(out)])
    assert res.exit_code == 0, res.output
    rows = {r["setting"]: r for r in _results(out)}
    assert rows["reward.after=3"]["status"] == "failed"
    assert "sensor unplugged" in rows["reward.after=3"]["error"]
    assert "\n" not in rows["reward.after=3"]["error"]
    assert rows["reward.after=100000"]["status"] == "done"
    assert "1 failed" in res.stdout
    summary = json.loads((out / "summary.json").read_text())
    assert summary["failed"] == 1 and summary["done"] == 1


def test_interrupt_then_resume(runner, ray_free, tmp_path: Path, tiny_toml: Path) -> None:
    spec = _spec(tiny_toml, ["ddpg.tau=0.01,0.05"], episodes=3)
    out = tmp_path / "sw"

    def ctrl_c_after_first(rows) -> None:
        if any(r.status == "done" for r in rows):
            raise KeyboardInterrupt

    first = sweep_run.run_sweep(spec, out, on_update=ctrl_c_after_first)
    assert first.interrupted
    done = {r.name for r in first.rows if r.status == "done"}
    assert 1 <= len(done) < 4
    stamps = {n: (out / "trials" / n / "summary.json").stat().st_mtime_ns for n in done}
    again = runner.invoke(app, ["sweep", "--resume", str(out)])
    assert again.exit_code == 0, again.output
    rows = _results(out)
    assert len(rows) == 4 and {r["status"] for r in rows} == {"done"}
    # finished trials were skipped, not trained again
    assert stamps == {n: (out / "trials" / n / "summary.json").stat().st_mtime_ns
                      for n in done}
    # a resumed or restarted trial is the same run as one that went straight through
    for t in sweep.plan(spec):
        if t.name not in done:
            straight = train(t.config, tmp_path / f"straight-{t.name}")
            got = json.loads((out / "trials" / t.name / "summary.json").read_text())
            assert got["final_reward"] == pytest.approx(straight.final_reward, abs=1e-6)
            break
    bad = runner.invoke(app, ["sweep", "--resume", str(out), "--seeds", "0"])
    assert bad.exit_code == 2 and "drop --seeds" in bad.stderr



def test_optuna_repeats_each_setting_at_every_seed(runner, ray_free, tmp_path: Path,
                                                   tiny_toml: Path) -> None:
    pytest.importorskip("optuna")
    out = tmp_path / "sw"
    res = runner.invoke(app, ["sweep", "--config", str(tiny_toml), "--seeds", "0-1",
                              "--search", "optuna", "--samples", "2", "--episodes", "2",
                              "--sample", "ddpg.tau=loguniform:0.001:0.1",
                              "--run-dir", str(out)])
    assert res.exit_code == 0, res.output
    rows = _results(out)
    assert len(rows) == 4 and {r["status"] for r in rows} == {"done"}
    by_setting: dict[str, set[str]] = {}
    for r in rows:
        by_setting.setdefault(r["setting"], set()).add(r["seed"])
    assert len(by_setting) == 2 and all(s == {"0", "1"} for s in by_setting.values())
    for trial in (out / "trials").iterdir():
        tau = json.loads((trial / "config.json").read_text())["ddpg"]["tau"]
        assert 0.001 <= tau <= 0.1
