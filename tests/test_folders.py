"""Every folder a command writes knows whose it is: markers, refusals, the lock, resumes
that fail without changing a file, and what killed commands leave behind."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load, save

from tests.conftest import TINY_TOML
from tests.test_pretrain import TINY as TINY_RNN
from tests.test_pretrain import _cfg
from tests.test_trainer import tiny
from vinci_cli import fileio, folders
from vinci_cli.cli import app
from vinci_cli.errors import InputError
from vinci_cli.model import pretrain as P
from vinci_cli.model import pretrain_data as PD
from vinci_cli.model import store
from vinci_cli.model.sketch_rnn import SketchRNN, SketchRNNConfig
from vinci_cli.rl.trainer import train
from vinci_cli.sketch.doodles import make_doodles

TOML = TINY_TOML
PRETRAIN_ARGS = ["--data", "shapes", "--doodles-train", "40", "--enc-rnn-size", "8",
                 "--dec-rnn-size", "16", "--z-size", "4", "--num-mixture", "3",
                 "--batch-size", "10", "--steps", "2", "--seed", "1", "--device", "cpu"]


def _hashes(folder: Path) -> dict[str, str]:
    """Every file under ``folder`` (less the lock file) and its SHA-256."""
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file() and p.name != folders.LOCK_FILE}


def _one_line(result, code: int) -> str:
    assert result.exit_code == code, (result.stdout, result.stderr)
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, result.stderr
    assert "Traceback" not in result.stderr
    return lines[0]


@pytest.fixture
def toml(tmp_path: Path) -> Path:
    f = tmp_path / "tiny.toml"
    f.write_text(TOML)
    return f


def _cli_train(runner, *args: str):
    return runner.invoke(app, ["train", *args])


def _new_train(runner, run: Path, toml: Path, episodes: str = "2"):
    return _cli_train(runner, "--reward", "black-pixels", "--episodes", episodes,
                      "--run-dir", str(run), "--config", str(toml), "--device", "cpu")


@pytest.fixture(scope="module")
def tiny_splits() -> PD.Splits:
    d = make_doodles(36, np.random.default_rng(0), classes=["sun", "house", "star"]).sketches
    return PD.Splits(d[:30], d[30:], [])


def _store_model(name: str = "cat") -> Path:
    model = SketchRNN(SketchRNNConfig(dec_rnn_size=8, num_mixture=2, conditional=False,
                                      scale_factor=7.0), generator=torch.Generator().manual_seed(0))
    src = store.models_dir().parent / "src" / name
    model.save(src)
    store.import_model(src, name=name)
    return store.models_dir() / name


# ----------------------------------------------------------------------------- the module


def test_markers_and_the_files_of_earlier_versions(tmp_path: Path) -> None:
    run = tmp_path / "run"
    train(tiny(episodes=1), run)
    marker = json.loads((run / folders.MARKER).read_text())
    assert marker == {"kind": "train-run", "format_version": 1}
    assert folders.kind_of(run) == folders.TRAIN_RUN
    (run / folders.MARKER).unlink()  # as an earlier Vinci left it
    assert folders.kind_of(run) == folders.TRAIN_RUN
    model = _store_model()
    assert folders.kind_of(model) == folders.MODEL
    (model / folders.MARKER).unlink()
    assert folders.kind_of(model) == folders.MODEL
    (tmp_path / "rep").mkdir()
    (tmp_path / "rep" / "scores.json").write_text('{"format": "vinci-torrance"}')
    assert folders.kind_of(tmp_path / "rep") == folders.REPORT
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "index.html").write_text("<p>mine</p>")
    assert folders.kind_of(tmp_path / "mine") is None
    (tmp_path / "odd").mkdir()
    (tmp_path / "odd" / folders.MARKER).write_text('{"kind": "spaceship"}')
    with pytest.raises(InputError, match="unknown kind 'spaceship'"):
        folders.kind_of(tmp_path / "odd")


def test_check_accepts_missing_empty_and_own_resumes_only(tmp_path: Path) -> None:
    folders.check(tmp_path / "new", folders.TRAIN_RUN)
    (tmp_path / "empty").mkdir()
    folders.check(tmp_path / "empty", folders.REPORT)
    (tmp_path / "file").write_text("x")
    with pytest.raises(InputError, match="is a file, not a folder"):
        folders.check(tmp_path / "file", folders.TRAIN_RUN)
    with pytest.raises(InputError, match="no such folder"):
        folders.check(tmp_path / "new", folders.TRAIN_RUN, resume=True)
    (tmp_path / "mine").mkdir()
    for i in range(5):
        (tmp_path / "mine" / f"f{i}.txt").write_text("x")
    with pytest.raises(InputError, match=r"already holds 5 other files \(f0.txt, f1.txt, f2"):
        folders.check(tmp_path / "mine", folders.PRETRAIN_RUN)
    with pytest.raises(InputError, match=r"holds 5 other files .* not a run of vinci train"):
        folders.check(tmp_path / "mine", folders.TRAIN_RUN, resume=True)


def test_leftover_temp_files_are_recognised() -> None:
    assert fileio.is_leftover(".checkpoint-3.safetensors.ab_d1fgh.tmp")
    assert not fileio.is_leftover("notes.tmp")
    assert not fileio.is_leftover(".hidden.tmp")


def test_atomic_write_is_interrupted_and_its_temp_file_removed(tmp_path: Path) -> None:
    with pytest.raises(RuntimeError), fileio.atomic_open(tmp_path / "a.bin", "wb") as fh:
        fh.write(b"x")
        (tmp,) = [p for p in tmp_path.iterdir() if fileio.is_leftover(p.name)]
        raise RuntimeError
    assert list(tmp_path.iterdir()) == []
    tmp.write_bytes(b"killed")  # what a SIGKILL leaves
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / ".x.png.abcdefgh.tmp").write_bytes(b"killed")
    assert sorted(p.name for p in fileio.remove_leftovers(tmp_path)) == sorted(
        [".x.png.abcdefgh.tmp", tmp.name])
    assert [p.name for p in tmp_path.rglob("*")] == ["sub"]


# ----------------------------------------------------------------------------- train


def test_train_refuses_a_store_model(runner, toml: Path) -> None:
    entry = _store_model("cat")
    before = _hashes(entry)
    with pytest.raises(InputError, match="already holds a Sketch-RNN model"):
        train(tiny(episodes=1), entry)
    line = _one_line(_new_train(runner, entry, toml), 2)
    assert line == (f"error: --run-dir {entry} already holds a Sketch-RNN model; choose an "
                    "empty or new folder")
    assert _hashes(entry) == before
    assert "cat" in [m.name for m in store.list_models()]
    (entry / folders.MARKER).unlink()  # a store entry of the earlier Vinci: refused the same
    before = _hashes(entry)
    assert "Sketch-RNN model" in _one_line(_new_train(runner, entry, toml), 2)
    assert _hashes(entry) == before


def test_train_refuses_a_pretrain_run_and_pretrain_a_train_run(runner, tmp_path, toml,
                                                             tiny_splits) -> None:
    pre = tmp_path / "pre"
    P.pretrain(pre, "shapes", _cfg(steps=2), TINY_RNN, splits=tiny_splits)
    before = _hashes(pre)
    line = _one_line(_new_train(runner, pre, toml), 2)
    assert f"--run-dir {pre} already holds a run of vinci pretrain" in line
    assert _hashes(pre) == before

    run = tmp_path / "run"
    assert _new_train(runner, run, toml, "1").exit_code == 0
    before = _hashes(run)
    line = _one_line(runner.invoke(app, ["pretrain", *PRETRAIN_ARGS, "-o", str(run)]), 2)
    assert line == f"error: --run-dir {run} already holds a run of vinci train; choose an " \
                   "empty or new folder"
    with pytest.raises(InputError, match="already holds a run of vinci train"):
        P.pretrain(run, "shapes", _cfg(steps=2), TINY_RNN, splits=tiny_splits)
    line = _one_line(runner.invoke(app, ["pretrain", "--resume", str(run)]), 2)
    assert "holds a run of vinci train, not a run of vinci pretrain" in line
    assert _hashes(run) == before


def test_a_run_is_continued_only_with_resume(runner, tmp_path, toml) -> None:
    run = tmp_path / "run"
    assert _new_train(runner, run, toml, "1").exit_code == 0
    before = _hashes(run)
    line = _one_line(_new_train(runner, run, toml), 2)
    assert line == (f"error: --run-dir {run} already holds a run of vinci train; continue it "
                    f"with vinci train --resume {run} or choose a new folder")
    assert _hashes(run) == before
    res = _cli_train(runner, "--resume", str(run), "--episodes", "2")
    assert res.exit_code == 0, res.stderr


_HOLD = """
import sys, time
from vinci_cli import folders
with folders.lock(sys.argv[1]):
    print("locked", flush=True)
    time.sleep(60)
"""


def _holder(folder: Path) -> subprocess.Popen:
    folder.mkdir(parents=True, exist_ok=True)
    proc = subprocess.Popen([sys.executable, "-c", _HOLD, str(folder)], stdout=subprocess.PIPE,
                            text=True, cwd=Path(__file__).resolve().parents[1])
    assert proc.stdout is not None and proc.stdout.readline().strip() == "locked"
    return proc


def test_a_second_writer_is_refused_while_another_process_writes(runner, tmp_path,
                                                                 toml) -> None:
    run = tmp_path / "run"
    assert _new_train(runner, run, toml, "1").exit_code == 0
    proc = _holder(run)
    try:
        before = _hashes(run)
        line = _one_line(_cli_train(runner, "--resume", str(run), "--episodes", "2"), 1)
        assert line == (f"error: --resume {run}: another Vinci command is writing this folder "
                        f"(process {proc.pid}); wait for it to finish")
        assert _hashes(run) == before
        fresh = tmp_path / "fresh"  # two new runs into one folder: the second is refused
        holder2 = _holder(fresh)
        try:
            line = _one_line(_new_train(runner, fresh, toml, "1"), 1)
            assert "another Vinci command is writing this folder" in line
            assert _hashes(fresh) == {}
        finally:
            holder2.kill()
            holder2.wait()
    finally:
        proc.kill()
        proc.wait()
    # the lock goes with its process
    res = _cli_train(runner, "--resume", str(run), "--episodes", "2")
    assert res.exit_code == 0, res.stderr


def test_the_store_is_locked_while_a_model_is_imported(tmp_path) -> None:
    store.models_dir().mkdir(parents=True)
    proc = _holder(store.models_dir())
    try:
        with pytest.raises(folders.FolderInUseError, match=r"the model store .*another Vinci"):
            _store_model("cat")
    finally:
        proc.kill()
        proc.wait()
    assert not (store.models_dir() / "cat").exists()


def _nan_checkpoint(run: Path) -> None:
    meta = json.loads((run / "checkpoint.json").read_text())
    weights = run / meta["weights"]
    tensors = load(weights.read_bytes())
    # A named actor weight: the file's tensor order is a hash map's (it varies per process),
    # and "the first floating tensor" was sometimes one the resume does not read.
    first = min(k for k, t in tensors.items()
                if k.startswith("actor.") and t.is_floating_point() and t.numel() > 1)
    tensors[first] = torch.full_like(tensors[first], float("nan"))
    weights.write_bytes(save(tensors))


def test_a_failed_resume_changes_no_file(runner, tmp_path, toml) -> None:
    run = tmp_path / "run"
    assert _new_train(runner, run, toml, "2").exit_code == 0
    _nan_checkpoint(run)
    before = _hashes(run)
    line = _one_line(_cli_train(runner, "--resume", str(run), "--episodes", "3"), 2)
    assert line.startswith(f"error: --resume {str(run)!r}: the checkpoint's tensor ")
    assert line.endswith("holds NaN or infinite values; the run cannot continue from it")
    assert _hashes(run) == before
    with pytest.raises(InputError, match="NaN or infinite"):
        train(json_config(run), run, resume=True)
    assert _hashes(run) == before


def json_config(run: Path):
    from vinci_cli.rl.config import load_run_config

    return load_run_config(run)


def test_a_damaged_checkpoint_json_or_replay_changes_no_file(tmp_path) -> None:
    run = tmp_path / "run"
    cfg = tiny(episodes=2)
    train(cfg, run)
    meta = json.loads((run / "checkpoint.json").read_text())
    (run / "checkpoint.json").write_text(json.dumps({**meta, "rng": None}))
    before = _hashes(run)
    with pytest.raises(InputError, match=r"checkpoint\.json is damaged"):
        train(cfg.replace("train", episodes=3), run, resume=True)
    assert _hashes(run) == before
    (run / "checkpoint.json").write_text(json.dumps(meta))
    (run / meta["replay"]).write_bytes(b"not an npz")
    before = _hashes(run)
    with pytest.raises(InputError, match="unreadable replay buffer"):
        train(cfg.replace("train", episodes=3), run, resume=True)
    assert _hashes(run) == before


def test_a_run_of_the_earlier_version_resumes_and_leftovers_go(tmp_path) -> None:
    run = tmp_path / "run"
    cfg = tiny(episodes=2)
    train(cfg, run)
    (run / folders.MARKER).unlink()
    (run / folders.LOCK_FILE).unlink()
    killed = run / ".checkpoint-3.safetensors.k1lled_x.tmp"
    killed.write_bytes(b"\0" * 1024)  # what a checkpoint killed mid-write leaves
    train(cfg.replace("train", episodes=3), run, resume=True)
    assert not killed.exists()
    assert folders.kind_of(run) == folders.TRAIN_RUN and (run / folders.MARKER).is_file()
    assert len((run / "metrics.csv").read_text().splitlines()) == 4


# ----------------------------------------------------------------------------- pretrain


def test_pretrain_resume_with_nan_weights_changes_no_file(runner, tmp_path,
                                                         tiny_splits) -> None:
    run = tmp_path / "pre"
    P.pretrain(run, "shapes", _cfg(steps=2), TINY_RNN, splits=tiny_splits)
    weights = run / P.CHECKPOINT_WEIGHTS
    tensors = load(weights.read_bytes())
    key = next(k for k in tensors if k.startswith("model."))
    tensors[key] = torch.full_like(tensors[key], float("inf"))
    weights.write_bytes(save(tensors))
    before = _hashes(run)
    line = _one_line(runner.invoke(app, ["pretrain", "--resume", str(run), "--steps", "4"]), 2)
    assert line == (f"error: --resume: the checkpoint {weights} holds NaN or infinite values "
                    f"(tensor {key}); the run cannot continue from it")
    assert _hashes(run) == before


def test_pretrain_refuses_a_folder_of_other_files(runner, tmp_path) -> None:
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "config.json").write_text('{"mine": true}')
    (mine / "metrics.csv").write_text("a,b\n")
    before = _hashes(mine)
    line = _one_line(runner.invoke(app, ["pretrain", *PRETRAIN_ARGS, "-o", str(mine)]), 2)
    assert line == (f"error: --run-dir {mine} already holds 2 other files (config.json, "
                    "metrics.csv); choose an empty or new folder")
    assert _hashes(mine) == before


# ----------------------------------------------------------------------------- torrance


def test_torrance_refuses_a_folder_of_the_users(runner, tmp_path) -> None:
    site = tmp_path / "site"
    site.mkdir()
    (site / "index.html").write_text("<h1>my home page</h1>")
    before = _hashes(site)
    res = runner.invoke(app, ["torrance", "-o", str(site), "--model", "default"])
    line = _one_line(res, 2)
    assert line == (f"error: --output {site} already holds 1 other file (index.html); choose "
                    "an empty or new folder")
    assert _hashes(site) == before


def test_run_battery_refuses_before_any_work(tmp_path) -> None:
    from vinci_cli.creativity import run as battery_run

    site = tmp_path / "site"
    site.mkdir()
    (site / "index.html").write_text("<h1>mine</h1>")
    with pytest.raises(InputError, match="already holds 1 other file"):
        battery_run.run_battery([], [], None, None, str(site))  # type: ignore[arg-type]


# ----------------------------------------------------------------------------- the store


def test_a_killed_import_leaves_nothing_the_next_one_keeps(tmp_path) -> None:
    root = store.models_dir()
    root.mkdir(parents=True)
    (root / ".cat.ab12cd_e").mkdir()  # the earlier version's empty staging folder
    (root / ".staging-dog-zz99yy00").mkdir()
    (root / ".download-dog.q1w2e3r4.gen.json").write_text("{")
    _store_model("cat")
    entries = sorted(p.name for p in root.iterdir())
    assert entries == [folders.LOCK_FILE, "cat"]


def test_a_model_moved_aside_by_a_killed_force_import_is_put_back(tmp_path) -> None:
    entry = _store_model("cat")
    before = _hashes(entry)
    aside = store.models_dir() / ".old-cat-abcd1234"
    aside.mkdir()
    os.replace(entry, aside / "entry")  # killed between the two renames of --force
    _store_model("dog")
    assert _hashes(entry) == before and not aside.exists()


def test_force_replaces_only_a_model(runner, tmp_path) -> None:
    mine = store.models_dir() / "notes"
    mine.mkdir(parents=True)
    (mine / "todo.txt").write_text("mine")
    src = tmp_path / "m"
    SketchRNN(SketchRNNConfig(dec_rnn_size=8, num_mixture=2, conditional=False)).save(src)
    with pytest.raises(InputError, match="holds no model; it is left as it is"):
        store.import_model(src, name="notes", overwrite=True)
    assert (mine / "todo.txt").read_text() == "mine"
    res = runner.invoke(app, ["models", "import", str(src), "--name", "notes", "--force"])
    assert res.exit_code == 2 and "holds no model" in res.stderr
    entry = _store_model("cat")
    (entry / folders.MARKER).unlink()  # an entry of the earlier version is still a model
    store.import_model(src, name="cat", overwrite=True)
    assert folders.kind_of(entry) == folders.MODEL and (entry / folders.MARKER).is_file()


def test_lock_is_released_on_exit_and_reentered(tmp_path) -> None:
    with folders.lock(tmp_path):
        assert (tmp_path / folders.LOCK_FILE).read_text().strip() == str(os.getpid())
    with folders.lock(tmp_path):
        pass
    t0 = time.perf_counter()
    with folders.lock(tmp_path), pytest.raises(folders.FolderInUseError):  # never blocks
        with folders.lock(tmp_path):
            pass
    assert time.perf_counter() - t0 < 5
