"""`vinci draw` with Sketch-RNN models and trained agents continuing a seed."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner

from tests.conftest import SHARED_MODELS
from vinci_cli.cli import app
from vinci_cli.sketch.shapes import seed_shape

SHEEP = str(SHARED_MODELS / "sheep.gen.json")
BIRD = str(SHARED_MODELS / "bird.gen.json")
needs_models = pytest.mark.skipif(
    not SHARED_MODELS.is_dir(), reason=f"needs the shared models at {SHARED_MODELS}"
)


def _run(runner: CliRunner, *args: str):
    return runner.invoke(app, ["draw", *args])


def _ok(runner: CliRunner, *args: str):
    res = _run(runner, *args)
    assert res.exit_code == 0, res.stderr + res.stdout
    return res


def _fails(runner: CliRunner, *args: str) -> str:
    res = _run(runner, *args)
    assert res.exit_code == 2, (res.exit_code, res.stdout, res.stderr)
    err = res.stderr.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    return err


def _records(path: Path) -> list[dict]:
    doc = json.loads(path.read_text())
    return doc if isinstance(doc, list) else [doc]


@pytest.mark.shared
@needs_models
def test_eight_sheep_from_a_circle(runner: CliRunner, tmp_path: Path) -> None:
    grid = tmp_path / "grid.png"
    _ok(runner, "--model", SHEEP, "--seed-shape", "circle", "-n", "8", "--seed", "1",
        "--max-len", "120", "-o", str(grid))
    img = np.asarray(Image.open(grid).convert("RGB"))
    red = (img[..., 0] > 180) & (img[..., 1] < 90) & (img[..., 2] < 90)
    dark = img.sum(axis=-1) < 200
    assert red.sum() > 500 and dark.sum() > 2000  # the seed in red, the sheep in black
    out = tmp_path / "grid.json"
    _ok(runner, "--model", SHEEP, "--seed-shape", "circle", "-n", "8", "--seed", "1",
        "--max-len", "120", "-o", str(out))
    circle = seed_shape("circle")
    recs = _records(out)
    assert len(recs) == 8
    for r in recs:
        s = np.asarray(r["strokes"], dtype=np.float32)
        assert r["n_seed"] == len(circle) and np.allclose(s[: len(circle)], circle, atol=1e-3)
        assert len(s) > len(circle) + 5
        assert r["model"] == "sheep" and r["temperature"] == 0.5 and r["seed"] == 1


@pytest.mark.shared
@needs_models
def test_a_store_name_after_import(runner: CliRunner, tmp_path: Path) -> None:
    res = runner.invoke(app, ["models", "import", SHEEP])
    assert res.exit_code == 0, res.stderr
    out = tmp_path / "one.json"
    _ok(runner, "--model", "sheep", "--seed-shape", "egg", "--max-len", "30", "--seed", "0",
        "-o", str(out))
    assert _records(out)[0]["model"] == "sheep"


@pytest.mark.shared
@needs_models
def test_models_round_robin_temperature_and_seed(runner: CliRunner, tmp_path: Path) -> None:
    a, b, c = tmp_path / "a.json", tmp_path / "b.json", tmp_path / "c.json"
    args = ["--model", SHEEP, "--model", BIRD, "--seed-shape", "square", "-n", "5",
            "--temperature", "0.3", "--max-len", "40"]
    _ok(runner, *args, "--seed", "3", "-o", str(a))
    _ok(runner, *args, "--seed", "3", "-o", str(b))
    _ok(runner, *args, "--seed", "4", "-o", str(c))
    ra, rb, rc = _records(a), _records(b), _records(c)
    assert [r["model"] for r in ra] == ["sheep", "bird", "sheep", "bird", "sheep"]
    assert all(r["temperature"] == 0.3 for r in ra)
    assert ra == rb  # --seed repeats exactly
    assert [r["strokes"] for r in ra] != [r["strokes"] for r in rc]


@pytest.mark.shared
@needs_models
def test_seed_file_continuation(runner: CliRunner, tmp_path: Path) -> None:
    svg = tmp_path / "person.svg"
    svg.write_text(
        '<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 100 100">'
        '<polyline points="10,10 60,10 60,60" fill="none" stroke="black"/></svg>'
    )
    out = tmp_path / "cont.json"
    _ok(runner, "--model", SHEEP, "--seed-file", str(svg), "--max-len", "30", "--seed", "2",
        "-o", str(out))
    (rec,) = _records(out)
    assert rec["n_seed"] >= 3 and len(rec["strokes"]) > rec["n_seed"]


def test_no_model_draws_the_seed_alone_with_a_note(runner: CliRunner, tmp_path: Path,
                                                  monkeypatch) -> None:
    from vinci_cli.model import store

    monkeypatch.setattr(store, "default_available", lambda: False)
    out = tmp_path / "out.json"
    res = _ok(runner, "--seed-shape", "circle", "-o", str(out))
    assert "no drawing model is available" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
    (rec,) = _records(out)
    assert rec["n_seed"] == len(rec["strokes"]) == len(seed_shape("circle"))


def test_default_model_continues_the_circle(runner: CliRunner, tmp_path: Path) -> None:
    from vinci_cli.model import store

    if not store.default_available():
        pytest.skip("the embedded default model is not in this build yet")
    out = tmp_path / "out.json"
    res = _ok(runner, "--seed-shape", "circle", "--seed", "0", "-o", str(out))
    assert "no drawing model" not in res.stderr
    (rec,) = _records(out)
    assert rec["model"] == "default" and len(rec["strokes"]) > rec["n_seed"]


def test_generate_and_test_model_draws_its_best_candidates(runner: CliRunner,
                                                           tmp_path: Path) -> None:
    out = tmp_path / "best.json"
    _ok(runner, "--model", "best2:default", "--seed-shape", "circle", "-n", "2",
        "--max-len", "10", "--seed", "0", "-o", str(out))
    recs = _records(out)
    assert len(recs) == 2 and all(r["model"] == "default" and r["best_of"] == 2 for r in recs)
    assert all(len(r["strokes"]) > r["n_seed"] for r in recs)
    res = _run(runner, "--model", "best0:default", "-o", str(tmp_path / "x.json"))
    assert res.exit_code == 2 and "best0:default" in res.stderr


@pytest.mark.shared
@needs_models
def test_agent_continues_a_seed(runner: CliRunner, tmp_path: Path) -> None:
    cfg = tmp_path / "train.toml"
    cfg.write_text('max_strokes = 8\n[env_options]\nencoder = "none"\n')
    run = tmp_path / "run"
    res = runner.invoke(app, ["train", "--reward", "black-pixels", "--episodes", "1",
                              "--config", str(cfg), "--run-dir", str(run)])
    assert res.exit_code == 0, res.stderr
    out = tmp_path / "agent.json"
    _ok(runner, "--agent", str(run), "--seed-shape", "line", "-n", "2", "--seed", "0",
        "-o", str(out))
    line = seed_shape("line")
    recs = _records(out)
    assert len(recs) == 2
    for r in recs:
        s = np.asarray(r["strokes"], dtype=np.float32)
        assert np.allclose(s[: len(line)], line, atol=1e-3) and len(s) > len(line)
        assert r["agent"] == str(run)
    err = _fails(runner, "--agent", str(run), "--model", SHEEP, "--seed-shape", "line",
                 "-o", str(out))
    assert "--agent" in err and "--model" in err


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--model", "no-such-model", "--seed-shape", "circle"], "model 'no-such-model'"),
        (["--agent", "/no/such/run", "--seed-shape", "circle"], "/no/such/run"),
        (["--model", "x", "--seed-shape", "circle", "--temperature", "0"], "--temperature"),
    ],
)
def test_bad_input(runner: CliRunner, tmp_path: Path, args, needle) -> None:
    assert needle in _fails(runner, *args, "-o", str(tmp_path / "o.svg"))


def test_svg_without_paths_and_empty_seed(runner: CliRunner, tmp_path: Path) -> None:
    svg = tmp_path / "empty.svg"
    svg.write_text('<svg xmlns="http://www.w3.org/2000/svg"><rect width="5" height="5"/></svg>')
    assert str(svg) in _fails(runner, "--seed-file", str(svg), "-o", str(tmp_path / "o.svg"))
    empty = tmp_path / "empty.json"
    empty.write_text('{"strokes": [], "n_seed": 0}')
    err = _fails(runner, "--seed-file", str(empty), "-o", str(tmp_path / "o.svg"))
    assert str(empty) in err


@pytest.mark.shared
@needs_models
def test_summary_line_off_a_terminal_progress_bar_on_one(runner: CliRunner, tmp_path: Path,
                                                         monkeypatch) -> None:
    args = ("--model", SHEEP, "--model", BIRD, "--seed-shape", "circle", "-n", "3", "--seed",
            "1", "--max-len", "30", "-o", str(tmp_path / "a.json"))
    res = _ok(runner, *args)
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("draw: 3 sketch(es) by sheep@0.5, bird@0.5 in ")
    monkeypatch.setattr("vinci_cli.cli.common.is_tty", lambda: True)
    monkeypatch.setattr("vinci_cli.cli.draw.is_tty", lambda: True)
    res = _ok(runner, *args)
    assert "draw" in res.stderr and "done" in res.stderr and "sketch(es) by" not in res.stderr


def test_help_lists_the_seed_shapes_and_defaults(runner: CliRunner) -> None:
    from vinci_cli.sketch.render import RenderStyle
    from vinci_cli.sketch.shapes import seed_shape_names

    res = _run(runner, "--help")
    assert res.exit_code == 0
    # help text wraps long words at their hyphens: join those back
    text = " ".join(res.stdout.replace("│", " ").replace("-\n", "-").split())
    text = text.replace("- ", "-")
    assert all(name in text for name in seed_shape_names())
    assert "[required]" in text and f"default: ({RenderStyle.size})" in text
