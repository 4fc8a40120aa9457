"""`vinci rewards list|show` through the CLI (CliRunner, stdout and stderr apart)."""

from __future__ import annotations

import json
import sys

import pytest

from tests.test_rewards import make_dist
from vinci_cli.cli import app

KEYS = ["name", "description", "package", "version", "status", "error", "preset"]


@pytest.fixture
def broken(tmp_path, monkeypatch):
    make_dist(
        tmp_path,
        "vinci-cli-test",
        {"c-nan": "cp_bad:nan", "c-import": "cp_missing:reward"},
        {"cp_bad": "def nan(sketch):\n    return float('nan')\n"},
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    yield
    sys.modules.pop("cp_bad", None)


def test_list_json_has_exactly_the_documented_keys(runner):
    result = runner.invoke(app, ["rewards", "list", "--json"])
    assert result.exit_code == 0, result.stderr
    rows = json.loads(result.stdout)
    assert [r["name"] for r in rows] == sorted(r["name"] for r in rows)
    for row in rows:
        assert list(row) == KEYS
    by_name = {r["name"]: r for r in rows}
    assert by_name["pixels"]["status"] == "ok" and by_name["pixels"]["error"] is None
    assert by_name["symmetry"]["package"] == "vinci-reward-symmetry"
    assert by_name["black-pixels"]["preset"]["env"] == {"snap": True, "reward_mode": "delta"}
    assert by_name["pixels"]["preset"] == {}


def test_list_table_shows_broken_plugins_and_the_rest(runner, broken):
    result = runner.invoke(app, ["rewards", "list"], env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.stderr
    for name in ("pixels", "black-pixels", "symmetry", "c-nan", "c-import"):
        assert name in result.stdout
    assert "broken" in result.stdout and "vinci-cli-test" in result.stdout
    rows = {
        r["name"]: r for r in json.loads(runner.invoke(app, ["rewards", "list", "--json"]).stdout)
    }
    assert rows["c-nan"]["status"] == "broken" and "finite" in rows["c-nan"]["error"]
    assert rows["c-import"]["status"] == "broken" and "cp_missing" in rows["c-import"]["error"]
    assert rows["black-pixels"]["status"] == "ok"


def test_list_in_a_narrow_terminal_is_a_block_a_reward(runner, broken):
    result = runner.invoke(app, ["rewards", "list"], env={"COLUMNS": "80"})
    assert result.exit_code == 0, result.stderr
    lines = result.stdout.splitlines()
    assert max(len(line) for line in lines) <= 80 and not any(
        line != line.rstrip() for line in lines)
    heads = {line.split()[0]: line for line in lines if line and not line.startswith(" ")}
    assert heads["symmetry"].startswith("symmetry  vinci-reward-symmetry ")
    assert heads["pixels"].endswith(" ok") and "broken" in heads["c-nan"]
    text = " ".join(line.strip() for line in lines)
    assert "(N_gen - N_ref)/N_ref" in text  # the description, whole, under its name


def test_show_lists_options_with_types_and_defaults(runner):
    result = runner.invoke(app, ["rewards", "show", "pixels"], env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.stderr
    assert "n_ref" in result.stdout and "14220" in result.stdout and "int" in result.stdout
    out = json.loads(runner.invoke(app, ["rewards", "show", "symmetry", "--json"]).stdout)
    assert out["kind"] == "factory" and out["package"] == "vinci-reward-symmetry"
    opts = {o["name"]: o for o in out["options"]}
    assert opts["axis"]["default"] == "best" and "vertical" in opts["axis"]["type"]


def test_show_unknown_reward_is_a_one_line_usage_error(runner):
    result = runner.invoke(app, ["rewards", "show", "no-such-reward"])
    assert result.exit_code == 2
    assert "unknown reward" in result.stderr and "pixels" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1 and "Traceback" not in result.stderr


def test_show_broken_plugin_reports_its_error(runner, broken):
    result = runner.invoke(app, ["rewards", "show", "c-nan", "--json"])
    assert result.exit_code == 0
    out = json.loads(result.stdout)
    assert out["status"] == "broken" and "not a finite number" in out["error"]
