"""Trust and data safety: a run folder never runs code, plugins fail in one line, user text is
never markup (docs/security.md). Each reproduced case asserts the exit code, the one stderr
line, that the files that existed before are byte-identical after, and that the payload did
not run."""

from __future__ import annotations

import functools
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from tests.conftest import TINY_TOML
from vinci_cli.cli import app
from vinci_cli.errors import InputError, PluginError
from vinci_cli.rewards import guard
from vinci_cli.rewards.guard import UntrustedRewardError, refusal
from vinci_cli.rewards.registry import RewardSpecError, load_reward, probe_sketch, resolve
from vinci_cli.rl.config import load_run_config
from vinci_cli.rl.trainer import load_agent

TOML = TINY_TOML


def _snapshot(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file()}


def _unchanged(before: dict[str, bytes], root: Path) -> None:
    after = _snapshot(root)
    for name, data in before.items():
        assert after.get(name) == data, f"{name} changed"


def _one_line(res) -> str:
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert "Traceback" not in res.stderr
    return lines[0]


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One tiny trained run (black-pixels, 1 episode), copied by each test."""
    root = tmp_path_factory.mktemp("trained")
    (root / "tiny.toml").write_text(TOML)
    res = CliRunner().invoke(app, ["train", "--reward", "black-pixels", "--episodes", "1",
                                   "--run-dir", str(root / "run"), "--config",
                                   str(root / "tiny.toml"), "--device", "cpu"])
    assert res.exit_code == 0, res.stderr
    return root / "run"


@pytest.fixture
def work(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "tiny.toml").write_text(TOML)
    return tmp_path


def _poisoned(trained: Path, work: Path, reward: str, options: dict | None = None) -> Path:
    run = work / "run"
    shutil.copytree(trained, run)
    cfg = json.loads((run / "config.json").read_text())
    cfg["env"]["reward"] = reward
    cfg["env"]["reward_options"] = options or {}
    (run / "config.json").write_text(json.dumps(cfg))
    return run


def _payload(work: Path) -> tuple[dict, Path]:
    marker = work / "ran.txt"
    return {"args": f"echo RAN > {marker}", "shell": True}, marker


COMMANDS = {
    "evaluate": lambda run, out: ["evaluate", str(run), "-n", "1", "--json"],
    "draw": lambda run, out: ["draw", "--agent", str(run), "--seed-shape", "circle",
                              "-o", str(out / "d.png")],
    "torrance": lambda run, out: ["torrance", "--agent", str(run), "-o", str(out / "rep"),
                                  "--reference", "none"],
    "train --resume": lambda run, out: ["train", "--resume", str(run)],
}


# ---------------------------------------------------------------- data never runs code


@pytest.mark.parametrize("command", list(COMMANDS))
def test_a_run_folder_naming_code_is_refused(trained: Path, work: Path, command: str) -> None:
    options, marker = _payload(work)
    run = _poisoned(trained, work, "subprocess:run", options)
    before = _snapshot(work)
    res = CliRunner().invoke(app, COMMANDS[command](run, work))
    assert res.exit_code == 2, res.stderr
    line = _one_line(res)
    assert "config.json" in line and "subprocess:run" in line and "--trust-run" in line
    assert not marker.exists()
    _unchanged(before, work)
    assert set(_snapshot(work)) == set(before)  # nothing written either


@pytest.mark.parametrize("command", list(COMMANDS))
def test_trust_run_still_refuses_the_standard_library(trained: Path, work: Path,
                                                      command: str) -> None:
    options, marker = _payload(work)
    run = _poisoned(trained, work, "subprocess:run", options)
    before = _snapshot(work)
    res = CliRunner().invoke(app, [*COMMANDS[command](run, work), "--trust-run"])
    assert res.exit_code == 2, res.stderr
    line = _one_line(res)
    assert "standard library" in line and "subprocess" in line
    assert not marker.exists()
    _unchanged(before, work)


def test_a_reward_file_in_a_run_folder_is_not_imported(trained: Path, work: Path) -> None:
    marker = work / "imported.txt"
    evil = work / "evil.py"
    evil.write_text(f"open({str(marker)!r}, 'w').write('x')\n\ndef reward(sketch):\n"
                    "    return 0.0\n")
    run = _poisoned(trained, work, f"{evil}:reward")
    before = _snapshot(work)
    res = CliRunner().invoke(app, ["evaluate", str(run), "-n", "1"])
    assert res.exit_code == 2 and "--trust-run" in _one_line(res)
    assert not marker.exists()
    _unchanged(before, work)


def test_trust_run_loads_a_reward_file_and_its_prints_go_to_stderr(trained: Path,
                                                                   work: Path) -> None:
    plugin = work / "loud.py"
    plugin.write_text("print('hello from import')\n\ndef reward(sketch):\n"
                      "    print('hello from call')\n    return 0.25\n")
    run = _poisoned(trained, work, f"{plugin}:reward")
    res = CliRunner().invoke(app, ["evaluate", str(run), "-n", "1", "--json", "--trust-run"])
    assert res.exit_code == 0, res.stderr
    report = json.loads(res.stdout)  # a plugin's print never breaks --json
    assert report["mean"] == 0.25
    assert "hello from call" in res.stderr


def test_trust_run_needs_a_run(work: Path) -> None:
    res = CliRunner().invoke(app, ["train", "--trust-run", "--reward", "black-pixels"])
    assert res.exit_code == 2 and "--resume" in _one_line(res)
    res = CliRunner().invoke(app, ["draw", "--trust-run", "--seed-shape", "circle", "-o",
                                   str(work / "x.png")])
    assert res.exit_code == 2 and "--agent" in _one_line(res)
    assert not (work / "x.png").exists()


def test_library_trust_argument(trained: Path, work: Path) -> None:
    options, marker = _payload(work)
    run = _poisoned(trained, work, "subprocess:run", options)
    with pytest.raises(UntrustedRewardError, match="--trust-run"):
        load_run_config(run)
    with pytest.raises(UntrustedRewardError):
        load_agent(run)
    agent = load_agent(run, trust=True)  # trusted: the config loads, the reward does not
    with pytest.raises(RewardSpecError, match="standard library"):
        agent.make_env()
    assert not marker.exists()
    # a registered reward needs no trust
    cfg = json.loads((run / "config.json").read_text())
    cfg["env"]["reward"], cfg["env"]["reward_options"] = "black-pixels", {}
    (run / "config.json").write_text(json.dumps(cfg))
    assert load_run_config(run).env.reward == "black-pixels"


# ---------------------------------------------------------------- the trust rule


def _module(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, name: str, text: str) -> None:
    (tmp_path / f"{name}.py").write_text(text)
    monkeypatch.syspath_prepend(str(tmp_path))
    sys.modules.pop(name, None)


class _Callable:
    def __call__(self, sketch):
        return 0.0


def test_refusal_rule() -> None:
    here = __name__
    assert refusal(_one_line, here) is None  # a Python function defined here
    assert refusal(_Callable, here) is None  # a class whose instances are callable
    assert refusal(_Callable(), here) is None  # an instance of such a class
    assert "not a reward function" in refusal(print, "builtins")
    assert "not a reward function" in refusal(os.system, "os")  # a builtin function
    assert "standard library" in refusal(subprocess.run, "subprocess")
    assert "standard library" in refusal(subprocess.Popen.__init__, "subprocess")
    assert "no __call__" in refusal(subprocess.Popen, "subprocess")
    assert "no __call__" in refusal(dict, "builtins")
    assert "not a reward function" in refusal(functools.partial(print), here)
    assert "defined in" in refusal(json.loads, here)  # imported, not defined here
    from vinci_cli import fileio
    from vinci_cli.rewards import builtin

    assert "Vinci engine module" in refusal(fileio.write_bytes, "vinci_cli.fileio")
    fn = next(v for v in vars(builtin).values()
              if callable(v) and getattr(v, "__module__", "") == builtin.__name__)
    assert refusal(fn, builtin.__name__) is None
    assert guard.refused_module("os.path") and guard.refused_module("numpy.linalg")
    assert guard.refused_module("torch") and guard.refused_module("vinci_cli.cli")
    assert guard.refused_module("my_rewards") is None


@pytest.mark.parametrize("spec", ["subprocess:run", "os:system", "builtins:eval",
                                  "shutil:rmtree", "numpy:save", "vinci_cli.fileio:write_bytes",
                                  "antigravity:x"])
def test_specs_naming_the_standard_library_or_engine_are_refused(spec: str) -> None:
    before = set(sys.modules)
    with pytest.raises(RewardSpecError, match="not a reward plugin"):
        resolve(spec)
    assert "antigravity" not in set(sys.modules) - before  # refused before importing


def test_specs_naming_imports_or_non_functions_are_refused(tmp_path: Path,
                                                           monkeypatch: pytest.MonkeyPatch,
                                                           ) -> None:
    _module(tmp_path, monkeypatch, "sec_mod", "import os\nfrom subprocess import run\n"
            "import functools\nlimit = functools.partial(print)\nclass Plain:\n    pass\n"
            "def good(sketch):\n    return 1.0\n")
    assert load_reward("sec_mod:good")(probe_sketch()) == 1.0
    for attr, why in (("run", "defined in subprocess"), ("os.system", "not a reward function"),
                      ("limit", "not a reward function"), ("Plain", "no __call__")):
        with pytest.raises(RewardSpecError, match=why):
            resolve(f"sec_mod:{attr}")
    with pytest.raises(RewardSpecError, match="defined in"):
        resolve(f"{tmp_path / 'sec_mod.py'}:run")


# ---------------------------------------------------------------- the plugin guard


def test_guard_turns_every_escape_into_a_plugin_error(capsys: pytest.CaptureFixture) -> None:
    class Boom(BaseException):
        pass

    def exits(sketch):
        sys.exit(0)

    def boom(sketch):
        raise Boom("custom")

    def huge(sketch):
        return 10**400

    def loud(sketch):
        print("noise")
        return 0.5

    def interrupt(sketch):
        raise KeyboardInterrupt

    sk = probe_sketch()
    with pytest.raises(PluginError, match=r"SystemExit .*sys\.exit\(0\)"):
        load_reward(exits)(sk)
    with pytest.raises(PluginError, match="Boom: custom"):
        load_reward(boom)(sk)
    with pytest.raises(PluginError, match="OverflowError"):
        load_reward(huge)(sk)
    with pytest.raises(KeyboardInterrupt):  # Ctrl-C still stops a run
        load_reward(interrupt)(sk)
    assert load_reward(loud)(sk) == 0.5
    out = capsys.readouterr()
    assert out.out == "" and "noise" in out.err

    def factory(scale: float = 1.0):
        raise SystemExit(3)

    with pytest.raises(PluginError, match=r"factory raised SystemExit"):
        load_reward(factory)


def test_guard_covers_import(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    f = tmp_path / "exits_on_import.py"
    f.write_text("import sys\nprint('imported')\nsys.exit(0)\n")
    with pytest.raises(PluginError, match="SystemExit"):
        load_reward(f"{f}:reward")
    out = capsys.readouterr()
    assert out.out == "" and "imported" in out.err


# ---------------------------------------------------------------- CLI one-liners


def _plugin(work: Path, body: str) -> str:
    f = work / "plug.py"
    f.write_text(body)
    return f"{f}:reward"


@pytest.mark.parametrize("body, expect", [
    ("import sys\n\ndef reward(sketch):\n    sys.exit(0)\n", "sys.exit(0)"),
    ("class Boom(BaseException):\n    pass\n\ndef reward(sketch):\n    raise Boom('bad')\n",
     "Boom: bad"),
    ("def reward(sketch):\n    return 10**400\n", "OverflowError"),
])
def test_train_with_a_failing_plugin_exits_1_in_one_line(work: Path, body: str,
                                                         expect: str) -> None:
    spec = _plugin(work, body)
    before = _snapshot(work)
    res = CliRunner().invoke(app, ["train", "--reward", spec, "--episodes", "1", "--run-dir",
                                   str(work / "r"), "--config", str(work / "tiny.toml")])
    assert res.exit_code == 1, (res.exit_code, res.stderr)
    line = _one_line(res)
    assert "reward plugin" in line and expect in line
    _unchanged(before, work)


def test_emoji_and_markup_in_user_text_print_as_typed(work: Path) -> None:
    before = _snapshot(work)
    res = CliRunner().invoke(app, ["train", "--reward", "./nope.py:smile", "--episodes", "1"])
    assert res.exit_code == 2
    line = _one_line(res)
    assert "./nope.py:smile:" in line and "\N{SMILING FACE WITH OPEN MOUTH AND SMILING EYES}" \
        not in line and "😄" not in line
    res = CliRunner().invoke(app, ["train", "--reward", "[red]x[/red]:y", "--episodes", "1"])
    assert res.exit_code == 2 and "[red]x[/red]:y" in _one_line(res)
    _unchanged(before, work)
    assert not (work / "runs").exists()


def test_models_import_refuses_control_characters(work: Path) -> None:
    import torch

    from vinci_cli.model import store
    from vinci_cli.model.sketch_rnn import SketchRNN, SketchRNNConfig
    from vinci_cli.model.sketch_rnn_js import write_gen_json

    model = SketchRNN(SketchRNNConfig(dec_rnn_size=8, num_mixture=2, conditional=False),
                      generator=torch.Generator().manual_seed(0))
    gen = write_gen_json(model, work / "cat.gen.json", name="cat")
    store.models_dir().mkdir(parents=True, exist_ok=True)
    before, store_before = _snapshot(work), sorted(os.listdir(store.models_dir()))
    for bad in ("evil\n", "ev\til", "evil\x1b[2J", "evil\x7f"):
        res = CliRunner().invoke(app, ["models", "import", str(gen), "--name", bad])
        assert res.exit_code == 2, res.stderr
        assert "model name" in _one_line(res)
        with pytest.raises(InputError):
            store.check_name(bad)
    assert sorted(os.listdir(store.models_dir())) == store_before
    _unchanged(before, work)


@pytest.mark.parametrize("args", [
    ["train", "--seed", "-1", "--episodes", "1"],
    ["draw", "--seed", "-1", "--seed-shape", "circle", "-o", "x.png"],
    ["torrance", "--seed", "-1", "--model", "default", "-o", "rep"],
    ["evaluate", "run", "--seed", "-1"],
    ["train", "--env-opt", "line_width=nan", "--episodes", "1"],
    ["train", "--env-opt", "line_width=inf", "--episodes", "1"],
])
def test_bad_numbers_are_one_line_input_errors(work: Path, args: list[str]) -> None:
    before = _snapshot(work)
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 2, res.stderr
    line = _one_line(res)
    assert ("--seed" in line) or ("line_width" in line)
    _unchanged(before, work)
    assert set(_snapshot(work)) == set(before)


@pytest.mark.parametrize("toml, field", [
    ("[train]\nbatch_size = 1.5\n", "batch_size"),
    ("[train]\nthreads = -1\n", "threads"),
    ("[ddpg]\ntau = nan\n", "tau"),
])
def test_bad_config_values_are_one_line_input_errors(work: Path, toml: str, field: str) -> None:
    (work / "bad.toml").write_text(toml)
    before = _snapshot(work)
    res = CliRunner().invoke(app, ["train", "--config", "bad.toml", "--episodes", "1",
                                   "--run-dir", "r"])
    assert res.exit_code == 2, res.stderr
    line = _one_line(res)
    assert field in line and "bad.toml" in line
    _unchanged(before, work)
    assert not (work / "r").exists()
