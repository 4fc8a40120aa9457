"""Sketch-RNN pre-training: data preparation, batching, augmentation, the loop, the CLI."""

from __future__ import annotations

import csv
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from vinci_cli.cli import app
from vinci_cli.errors import DataFormatError, InputError
from vinci_cli.model import pretrain as P
from vinci_cli.model import pretrain_config as PC
from vinci_cli.model import pretrain_data as PD
from vinci_cli.model.sketch_rnn import SketchRNN, SketchRNNConfig
from vinci_cli.sketch import strokes as S
from vinci_cli.sketch.doodles import make_doodles

TINY = SketchRNNConfig(enc_rnn_size=8, dec_rnn_size=16, z_size=4, num_mixture=3, max_seq_len=120)
ASSET = Path(__file__).resolve().parents[1] / "vinci_cli" / "model" / "assets" / "default"


@pytest.fixture(scope="module")
def tiny_splits() -> PD.Splits:
    d = make_doodles(36, np.random.default_rng(0), classes=["sun", "house", "star"]).sketches
    return PD.Splits(d[:30], d[30:], [])


def _cfg(**kw) -> PC.PretrainConfig:
    base = {"batch_size": 10, "steps": 6, "log_every": 2, "seed": 3}
    return PC.PretrainConfig(**{**base, **kw})


def _weights(path: Path) -> dict[str, torch.Tensor]:
    """The checkpoint's full-precision model weights."""
    _, tensors = P.read_checkpoint(path)
    return {k: v for k, v in tensors.items() if k.startswith("model.")}


# --------------------------------------------------------------------------- data


def test_prepare_filters_clips_and_normalises() -> None:
    short = np.array([[0, 0, 0], [10, 0, 0], [0, 2000, 1]], dtype=np.float32)
    long = np.zeros((50, 3), dtype=np.float32)
    long[-1, 2] = 1
    prep = PD.prepare(PD.Splits([short, long], [short], [long]), max_seq_len=10, offset_limit=1000)
    assert prep.dropped == 2 and prep.max_len == 3
    clipped = S.clip_offsets(short, 1000)
    assert prep.scale_factor == pytest.approx(S.dataset_scale_factor([clipped]))
    np.testing.assert_allclose(
        prep.splits.train[0][:, :2] * prep.scale_factor, clipped[:, :2], rtol=1e-6
    )
    assert np.array_equal(prep.splits.train[0][:, 2], short[:, 2])
    with pytest.raises(DataFormatError, match="max-seq-len"):
        PD.prepare(PD.Splits([long], [long], []), max_seq_len=10, offset_limit=1000)


def test_random_scale_bounds_and_purity() -> None:
    s = make_doodles(1, np.random.default_rng(1)).sketches[0]
    before = s.copy()
    for seed in range(20):
        out = PD.random_scale(s, 0.15, np.random.default_rng(seed))
        nz = np.abs(s[:, 0]) > 0
        ratio_x = out[nz, 0] / s[nz, 0]
        assert np.allclose(ratio_x, ratio_x[0]) and 0.85 <= ratio_x[0] <= 1.15
        assert np.array_equal(out[:, 2], s[:, 2])
    assert np.array_equal(s, before)


def test_augment_strokes_keeps_shape_and_stroke_ends() -> None:
    s = make_doodles(1, np.random.default_rng(4), classes=["flower"]).sketches[0]
    before = s.copy()
    assert np.array_equal(PD.augment_strokes(s, 0.0, np.random.default_rng(0)), s)
    out = PD.augment_strokes(s, 0.9, np.random.default_rng(0))
    assert np.array_equal(s, before), "input not mutated"
    assert len(out) < len(s)
    # Dropped points merge into their neighbour: stroke ends land on the same pixels.
    ends_in = S.to_absolute(s)[s[:, 2] == 1]
    ends_out = S.to_absolute(out)[out[:, 2] == 1]
    np.testing.assert_allclose(ends_in, ends_out, atol=1e-3)
    # Merging row t into row t-1 removes point t-1; magenta allows it from the 4th row of a
    # stroke on, so each stroke keeps its first two points (and its last one).
    for a, b in zip(S.stroke3_to_polylines(s), S.stroke3_to_polylines(out), strict=True):
        k = min(2, len(a))
        np.testing.assert_allclose(a[:k], b[:k], atol=1e-3)
    again = PD.augment_strokes(s, 0.9, np.random.default_rng(0))
    assert np.array_equal(out, again)


def test_pad_batch_stroke5_and_end_tokens() -> None:
    a = np.array([[1, 2, 0], [3, 4, 1]], dtype=np.float32)
    b = np.array([[5, 6, 1]], dtype=np.float32)
    batch = PD.pad_batch([a, b], 4)
    assert batch.x5.shape == (2, 4, 5) and batch.lengths.tolist() == [2, 1]
    assert batch.x5[0, :2].tolist() == [[1, 2, 1, 0, 0], [3, 4, 0, 1, 0]]
    assert batch.x5[0, 2:].tolist() == [[0, 0, 0, 0, 1]] * 2
    assert batch.x5[1, 1:].tolist() == [[0, 0, 0, 0, 1]] * 3
    assert np.all(batch.x5[..., 2:].sum(-1) == 1)
    with pytest.raises(ValueError):
        PD.pad_batch([a], 1)


def test_epoch_batches_deterministic_disjoint_and_length_sorted() -> None:
    lengths = np.random.default_rng(0).integers(5, 80, size=95)
    one = PD.epoch_batches(7, 2, lengths, 10, 3)
    two = PD.epoch_batches(7, 2, lengths, 10, 3)
    other = PD.epoch_batches(7, 3, lengths, 10, 3)
    assert len(one) == PD.steps_per_epoch(95, 10) == 9
    assert all(np.array_equal(x, y) for x, y in zip(one, two, strict=True))
    assert not all(np.array_equal(x, y) for x, y in zip(one, other, strict=True))
    flat = np.concatenate(one)
    assert len(flat) == len(set(flat.tolist())) == 90
    # Inside a pool of 3 batches sketches are sorted, so a batch spans a narrow length range.
    spread = np.mean([np.ptp(lengths[b]) for b in one])
    random_spread = np.mean([np.ptp(lengths[b]) for b in PD.epoch_batches(7, 2, lengths, 10, 1)])
    assert spread < random_spread


def test_batch_losses_rescale_to_n_max(tiny_splits) -> None:
    """Padding a batch to its own length gives magenta's N_max-normalised offset loss."""
    model = P._build_model(TINY, 0)
    model.eval()
    sk = [S.normalise(s, 20.0) for s in tiny_splits.train[:5]]
    n_max = max(len(s) for s in sk) + 30
    own = PD.make_batch(sk, range(5), n_max, PC.PretrainConfig(), None)
    assert own.x5.shape[1] == max(len(s) for s in sk) + 1
    full = PD.pad_batch(sk, n_max)
    with torch.no_grad():
        a = P.batch_losses(model, own, n_max, torch.device("cpu"), torch.Generator().manual_seed(0))
        b = model.losses(
            torch.from_numpy(full.x5),
            torch.from_numpy(full.lengths),
            torch.Generator().manual_seed(0),
        )
    assert float(a.offset) == pytest.approx(float(b.offset), rel=1e-5)
    assert float(a.kl) == pytest.approx(float(b.kl), rel=1e-5)
    # Only the repeated end tokens are left out of the pen term.
    assert 0 < float(a.pen) <= float(b.pen)


def test_schedules_follow_magenta() -> None:
    cfg = PC.PretrainConfig()
    assert PC.learning_rate(cfg, 0) == pytest.approx(1e-3)
    assert PC.learning_rate(cfg, 10**7) == pytest.approx(1e-5)
    assert PC.kl_weight(cfg, 0) == pytest.approx(0.01)
    assert PC.kl_weight(cfg, 10**7) == pytest.approx(0.5)
    assert PC.kl_weight(cfg, 1000) == pytest.approx(0.5 - 0.49 * 0.99995**1000)


def test_config_rejects_bad_values() -> None:
    with pytest.raises(InputError, match="batch-size"):
        PC.PretrainConfig(batch_size=0)
    with pytest.raises(InputError):
        PC.PretrainConfig(augment_stroke_prob=1.5)


# --------------------------------------------------------------------------- training


def test_training_reduces_loss(tmp_path, tiny_splits) -> None:
    d = make_doodles(100, np.random.default_rng(1), classes=["sun", "house", "star"]).sketches
    splits = PD.Splits(d, d[:10], [])
    cfg = _cfg(steps=30, learning_rate=5e-3)
    res = P.pretrain(tmp_path / "run", "shapes", cfg, TINY, splits=splits)
    rows = list(csv.DictReader((tmp_path / "run" / P.METRICS_FILE).open()))
    valid = [float(r["recon"]) for r in rows if r["split"] == "valid"]
    assert valid[-1] < valid[0] - 0.2
    assert res.step == 30 and not res.interrupted
    assert np.isfinite(res.valid["nll"])


def test_seed_repeats_exactly_and_run_dir_is_complete(tmp_path, tiny_splits) -> None:
    a = P.pretrain(tmp_path / "a", "shapes", _cfg(), TINY, splits=tiny_splits)
    P.pretrain(tmp_path / "b", "shapes", _cfg(), TINY, splits=tiny_splits)
    P.pretrain(tmp_path / "c", "shapes", _cfg(seed=4), TINY, splits=tiny_splits)
    wa, wb, wc = (_weights(tmp_path / k) for k in "abc")
    assert all(torch.equal(wa[k], wb[k]) for k in wa)
    assert not all(torch.equal(wa[k], wc[k]) for k in wa)
    run = tmp_path / "a"
    for name in (
        P.CHECKPOINT_FILE,
        P.CHECKPOINT_WEIGHTS,
        P.SETTINGS_FILE,
        P.METRICS_FILE,
        P.CURVE_FILE,
        "model.safetensors",
        "config.json",
    ):
        assert (run / name).is_file(), name
    assert (run / P.CURVE_FILE).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    model = SketchRNN.load(run)
    kept = [s for s in tiny_splits.train if len(s) <= TINY.max_seq_len]
    assert model.config.scale_factor == pytest.approx(S.dataset_scale_factor(kept))
    assert model.config.enc_rnn_size == 8 and model.config.max_seq_len <= TINY.max_seq_len
    assert a.valid["recon"] > 0


def test_resume_equals_uninterrupted_run(tmp_path, tiny_splits) -> None:
    # 3 steps per epoch: the straight run crosses epochs, the split one stops mid-epoch.
    straight = P.pretrain(tmp_path / "s", "shapes", _cfg(steps=8), TINY, splits=tiny_splits)
    P.pretrain(tmp_path / "r", "shapes", _cfg(steps=4), TINY, splits=tiny_splits)
    resumed = P.resume_pretrain(tmp_path / "r", steps=8, splits=tiny_splits)
    assert straight.step == resumed.step == 8
    # Bit-identical: every weight and every Adam moment (and Adam's step count).
    (js, ts), (jr, tr) = P.read_checkpoint(tmp_path / "s"), P.read_checkpoint(tmp_path / "r")
    assert set(ts) == set(tr) and any(k.startswith("adam.") for k in ts)
    assert all(torch.equal(ts[k], tr[k]) for k in ts)
    assert straight.valid == resumed.valid
    drop_wall = [{k: v for k, v in r.items() if k != "wall_s"} for r in js["rows"]]
    assert drop_wall == [{k: v for k, v in r.items() if k != "wall_s"} for r in jr["rows"]]


def test_bf16_steps_train_near_fp32_resume_exactly_and_are_recorded(tmp_path,
                                                                    tiny_splits) -> None:
    from dataclasses import replace

    fused = replace(TINY, recurrent_dropout_keep_prob=1.0)  # the fused LSTM, as drawers train
    fp32 = P.pretrain(tmp_path / "f", "shapes", _cfg(steps=6), fused, splits=tiny_splits)
    bf16 = P.pretrain(tmp_path / "b", "shapes", _cfg(steps=6, precision="bf16"), fused,
                      splits=tiny_splits)
    wf, wb = _weights(tmp_path / "f"), _weights(tmp_path / "b")
    assert any(not torch.equal(wf[k], wb[k]) for k in wf)  # the arithmetic did change
    assert all(wb[k].dtype == torch.float32 for k in wb)  # the weights stay fp32
    assert bf16.valid["recon"] == pytest.approx(fp32.valid["recon"], rel=0.05)
    assert P.load_settings(tmp_path / "b")[1].precision == "bf16"
    # Resumed bf16 training goes on exactly as one run.
    P.pretrain(tmp_path / "r", "shapes", _cfg(steps=3, precision="bf16"), fused,
               splits=tiny_splits)
    P.resume_pretrain(tmp_path / "r", steps=6, splits=tiny_splits)
    _, tb = P.read_checkpoint(tmp_path / "b")
    _, tr = P.read_checkpoint(tmp_path / "r")
    assert all(torch.equal(tb[k], tr[k]) for k in tb)
    with pytest.raises(InputError, match="--precision"):
        PC.PretrainConfig(precision="fp16")


def test_a_cpu_run_keeps_freed_memory(tmp_path, tiny_splits, monkeypatch) -> None:
    calls: list[bool] = []
    monkeypatch.setattr(P, "keep_freed_memory", lambda: calls.append(True) or True)
    P.pretrain(tmp_path / "k", "shapes", _cfg(steps=1), TINY, splits=tiny_splits)
    assert calls == [True]


def test_checkpoint_is_safetensors_and_json(tmp_path, tiny_splits) -> None:
    import json

    P.pretrain(tmp_path / "c", "shapes", _cfg(steps=2), TINY, splits=tiny_splits)
    doc = json.loads((tmp_path / "c" / P.CHECKPOINT_FILE).read_text())
    assert doc["format"] == P.CHECKPOINT_FORMAT and doc["format_version"] == P.CHECKPOINT_VERSION
    assert doc["step"] == 2 and doc["weights"] == P.CHECKPOINT_WEIGHTS
    assert not (tmp_path / "c" / P.OLD_CHECKPOINT_FILE).exists()


def test_old_pickle_checkpoint_is_refused_unread(tmp_path, tiny_splits, monkeypatch) -> None:
    import pickle

    run = tmp_path / "old"
    P.pretrain(run, "shapes", _cfg(steps=2), TINY, splits=tiny_splits)
    (run / P.CHECKPOINT_FILE).unlink()
    (run / P.OLD_CHECKPOINT_FILE).write_bytes(pickle.dumps({"step": 2}))

    def no_unpickling(*_a, **_k):
        raise AssertionError("the old checkpoint was unpickled")

    monkeypatch.setattr(torch, "load", no_unpickling)
    monkeypatch.setattr(pickle, "load", no_unpickling)
    monkeypatch.setattr(pickle, "loads", no_unpickling)
    with pytest.raises(InputError, match="old format version") as info:
        P.resume_pretrain(run, splits=tiny_splits)
    message = str(info.value)
    assert "\n" not in message and str(run / P.OLD_CHECKPOINT_FILE) in message
    assert "cannot be resumed" in message
    assert P.holds_run(run)


def test_saved_settings_with_the_old_grad_clip_key_are_an_error() -> None:
    with pytest.raises(InputError, match="grad_clip"):
        PC.PretrainConfig.from_dict({"grad_clip": 1.0})
    assert PC.PretrainConfig.from_dict({"grad_value_clip": 0.5}).grad_value_clip == 0.5


def test_no_training_loss_before_the_first_logged_rows(tmp_path, tiny_splits) -> None:
    seen: list[P.StepInfo] = []
    P.pretrain(tmp_path / "n", "shapes", _cfg(steps=3, log_every=2), TINY,
               on_step=seen.append, splits=tiny_splits)
    assert seen[0].step == 1 and seen[0].loss is None and seen[0].recon is None
    assert seen[1].loss is not None and np.isfinite(seen[1].loss)


def test_ctrl_c_saves_a_checkpoint_that_resumes_exactly(tmp_path, tiny_splits) -> None:
    P.pretrain(tmp_path / "s", "shapes", _cfg(steps=7), TINY, splits=tiny_splits)

    def interrupt(info: P.StepInfo) -> None:
        if info.step == 5:
            raise KeyboardInterrupt

    res = P.pretrain(
        tmp_path / "i", "shapes", _cfg(steps=7), TINY, on_step=interrupt, splits=tiny_splits
    )
    assert res.interrupted and res.step == 5
    assert P.read_checkpoint(tmp_path / "i")[0]["step"] == 5
    P.resume_pretrain(tmp_path / "i", splits=tiny_splits)
    ws, wi = _weights(tmp_path / "s"), _weights(tmp_path / "i")
    assert all(torch.equal(ws[k], wi[k]) for k in ws)


def test_unconditional_model_trains(tmp_path, tiny_splits) -> None:
    from dataclasses import replace

    res = P.pretrain(
        tmp_path / "u",
        "shapes",
        _cfg(steps=3),
        replace(TINY, conditional=False),
        splits=tiny_splits,
    )
    model = SketchRNN.load(tmp_path / "u")
    assert model.encoder is None and res.valid["kl"] == 0.0


def test_trains_a_few_steps_on_aaron_sheep(tmp_path, shared_data) -> None:
    from dataclasses import replace

    res = P.pretrain(
        tmp_path / "sheep",
        shared_data / "aaron_sheep.npz",
        _cfg(steps=2, batch_size=8),
        replace(TINY, max_seq_len=250),
    )
    assert res.step == 2 and res.n_train > 7000
    model = SketchRNN.load(tmp_path / "sheep")
    assert model.config.scale_factor == pytest.approx(18.52, abs=0.05)


def test_ndjson_is_split_by_seed_and_trains(tmp_path) -> None:
    import json

    path = tmp_path / "cats.ndjson"
    rng = np.random.default_rng(0)
    with path.open("w") as fh:
        for i in range(40):
            xs = np.cumsum(rng.integers(-9, 10, size=12)).tolist()
            ys = np.cumsum(rng.integers(-9, 10, size=12)).tolist()
            fh.write(
                json.dumps(
                    {
                        "word": "cat",
                        "key_id": str(i),
                        "drawing": [[xs[:6], ys[:6]], [xs[6:], ys[6:]]],
                    }
                )
                + "\n"
            )
    splits = PD.load_data(path, PC.PretrainConfig(seed=1))
    assert (len(splits.train), len(splits.valid), len(splits.test)) == (36, 2, 2)
    again = PD.load_data(path, PC.PretrainConfig(seed=1))
    assert all(np.array_equal(a, b) for a, b in zip(splits.valid, again.valid, strict=True))
    res = P.pretrain(tmp_path / "run", path, _cfg(steps=2), TINY)
    assert res.step == 2 and res.n_train == 36


# --------------------------------------------------------------------------- CLI


def _one_line_error(result, code: int = 2) -> str:
    assert result.exit_code == code, (result.stdout, result.stderr)
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, result.stderr
    assert "Traceback" not in result.stderr
    return lines[0]


def test_cli_missing_file(runner, tmp_path) -> None:
    line = _one_line_error(
        runner.invoke(
            app, ["pretrain", "--data", str(tmp_path / "no.npz"), "-o", str(tmp_path / "o")]
        )
    )
    assert "no.npz" in line and "no such file" in line


def test_cli_bad_data_spec(runner, tmp_path) -> None:
    bad = tmp_path / "sheep.csv"
    bad.write_text("1,2,3\n")
    line = _one_line_error(
        runner.invoke(app, ["pretrain", "--data", str(bad), "-o", str(tmp_path / "o")])
    )
    assert "--data" in line and "shapes" in line


def test_cli_corrupt_npz(runner, tmp_path) -> None:
    bad = tmp_path / "broken.npz"
    bad.write_bytes(b"PK\x03\x04 not really a zip")
    line = _one_line_error(
        runner.invoke(app, ["pretrain", "--data", str(bad), "-o", str(tmp_path / "o")])
    )
    assert "broken.npz" in line


def test_cli_usage_errors(runner, tmp_path) -> None:
    out = str(tmp_path / "o")
    _one_line_error(runner.invoke(app, ["pretrain", "-o", out]))  # no --data
    _one_line_error(
        runner.invoke(
            app, ["pretrain", "--data", "shapes", "--epochs", "1", "--steps", "2", "-o", out]
        )
    )
    line = _one_line_error(runner.invoke(app, ["pretrain", "--resume", out]))
    assert "checkpoint" in line
    line = _one_line_error(
        runner.invoke(app, ["pretrain", "--data", "shapes", "--batch-size", "0", "-o", out])
    )
    assert "batch-size" in line
    line = _one_line_error(
        runner.invoke(app, ["pretrain", "--data", "shapes", "--precision", "fp16", "-o", out])
    )
    assert "--precision" in line and "fp16" in line


def test_cli_help_names_fields_and_shows_dataclass_defaults(runner) -> None:
    result = runner.invoke(app, ["pretrain", "--help"], env={"COLUMNS": "200"})
    assert result.exit_code == 0
    text = " ".join(result.stdout.split())
    for flag in ("--run-dir", "--resume", "--grad-value-clip", "--enc-rnn-size",
                 "--learning-rate", "--doodles-train"):
        assert flag in text, flag
    assert "--grad-clip " not in text and "--enc-size" not in text
    default = PC.PretrainConfig().grad_value_clip
    assert f"element to ± this value. [default: {default}]" in text
    assert f"Passes over the training set. [default: {PC.PretrainConfig().epochs}]" in text
    assert f"[default: {SketchRNNConfig().enc_rnn_size}]" in text


def test_cli_old_checkpoint_is_one_line(runner, tmp_path, tiny_splits) -> None:
    run = tmp_path / "old"
    P.pretrain(run, "shapes", _cfg(steps=2), TINY, splits=tiny_splits)
    (run / P.CHECKPOINT_FILE).unlink()
    (run / P.OLD_CHECKPOINT_FILE).write_bytes(b"\x80\x04not read")
    line = _one_line_error(runner.invoke(app, ["pretrain", "--resume", str(run)]))
    assert P.OLD_CHECKPOINT_FILE in line and "old format version" in line
    line = _one_line_error(runner.invoke(app, ["pretrain", "--data", "shapes", "-o", str(run)]))
    assert "already holds a run" in line


@pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has CUDA")
def test_cli_cuda_without_a_gpu(runner, tmp_path) -> None:
    line = _one_line_error(
        runner.invoke(
            app, ["pretrain", "--data", "shapes", "--device", "cuda", "-o", str(tmp_path / "o")]
        )
    )
    assert "--device cuda" in line


def test_cli_trains_on_shapes_and_resumes(runner, tmp_path) -> None:
    out = tmp_path / "run"
    args = [
        "pretrain",
        "--data",
        "shapes",
        "--doodles-train",
        "40",
        "--enc-rnn-size",
        "8",
        "--dec-rnn-size",
        "16",
        "--z-size",
        "4",
        "--num-mixture",
        "3",
        "--batch-size",
        "10",
        "--steps",
        "3",
        "--seed",
        "1",
        "--device",
        "cpu",
        "-o",
        str(out),
    ]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.stderr
    assert "step 3/3" in result.stdout and "NLL" in result.stdout
    assert "nan" not in result.stderr
    assert "generating 40 training doodles" in result.stderr
    model = SketchRNN.load(out)
    assert model.config.dec_rnn_size == 16
    again = runner.invoke(app, args)
    assert "already holds a run" in _one_line_error(again)
    line = _one_line_error(
        runner.invoke(app, ["pretrain", "--resume", str(out), "--enc-rnn-size", "9"])
    )
    assert "--enc-rnn-size" in line
    more = runner.invoke(app, ["pretrain", "--resume", str(out), "--steps", "5"])
    assert more.exit_code == 0, more.stderr
    assert "step 5/5" in more.stdout


# --------------------------------------------------------------------------- --init, several --data


def _labelled_files(tmp_path: Path) -> tuple[Path, Path, Path]:
    """Two labelled doodle sets of classes (sun, house) and one of (sun, star)."""
    from vinci_cli.sketch.labelled import LabelledSet, LabelledSplit, save_labelled

    def one(name: str, seed: int, classes: tuple[str, str]) -> Path:
        d = make_doodles(30, np.random.default_rng(seed), classes=list(classes))
        sk = [np.asarray(s, np.float32) for s in d.sketches]
        lab = np.unique(d.labels, return_inverse=True)[1].astype(np.int64)  # 0 and 1
        split = lambda a, b: LabelledSplit(sk[a:b], lab[a:b])  # noqa: E731
        return save_labelled(tmp_path / name, LabelledSet(classes, split(0, 24), split(24, 30),
                                                          split(30, 30)))

    return (one("a.npz", 0, ("sun", "house")), one("b.npz", 1, ("sun", "house")),
            one("c.npz", 2, ("sun", "star")))


def test_several_labelled_sets_are_merged(tmp_path) -> None:
    a, b, c = _labelled_files(tmp_path)
    both = PD.load_data([a, b])
    one = PD.load_data(a)
    assert len(both.train) == 48 and both.classes == one.classes == ("sun", "house")
    assert all(np.array_equal(x, y) for x, y in zip(both.train[:24], one.train, strict=True))
    assert np.array_equal(both.labels[0][:24], one.labels[0])
    with pytest.raises(DataFormatError, match=r"c\.npz"):
        PD.load_data([a, c])
    with pytest.raises(InputError, match="labelled"):
        PD.load_data([a, "shapes"])
    with pytest.raises(InputError, match="no such file"):
        PD.load_data([a, tmp_path / "gone.npz"])


def test_init_trains_a_model_further_in_its_own_units(tmp_path) -> None:
    a, b, c = _labelled_files(tmp_path)
    base = P.pretrain(tmp_path / "base", str(a), _cfg(steps=3), TINY)
    start = SketchRNN.load(tmp_path / "base")
    assert base.step == 3
    run = P.Pretrainer(tmp_path / "more", [str(a), str(b)], _cfg(steps=4), SketchRNNConfig(),
                       torch.device("cpu"), init=start, init_source=str(tmp_path / "base"))
    # the init's weights and units, not a fresh model of the (default) config given
    assert run.model_config.scale_factor == start.config.scale_factor
    assert run.model_config.dec_rnn_size == TINY.dec_rnn_size
    assert all(torch.equal(v, start.state_dict()[k]) for k, v in run.model.state_dict().items())
    run.run()
    assert not all(torch.equal(v, start.state_dict()[k])
                   for k, v in SketchRNN.load(tmp_path / "more").state_dict().items())
    # resuming it continues exactly as one uninterrupted run
    P.Pretrainer(tmp_path / "straight", [str(a), str(b)], _cfg(steps=6), SketchRNNConfig(),
                 torch.device("cpu"), init=start, init_source="x").run()
    again = P.resume_pretrain(tmp_path / "more", steps=6)
    assert again.step == 6
    ws, wm = _weights(tmp_path / "straight"), _weights(tmp_path / "more")
    assert all(torch.equal(ws[k], wm[k]) for k in ws)
    assert SketchRNN.load(tmp_path / "more").config.scale_factor == start.config.scale_factor
    with pytest.raises(InputError, match="not those of --init"):
        P.Pretrainer(tmp_path / "bad", str(c), _cfg(), SketchRNNConfig(), torch.device("cpu"),
                     init=start, init_source="base")


def test_freeze_encoder_trains_the_decoder_only_and_resumes_exactly(tmp_path,
                                                                    tiny_splits) -> None:
    a, b, _ = _labelled_files(tmp_path)
    P.pretrain(tmp_path / "base", str(a), _cfg(steps=3), TINY)
    start = SketchRNN.load(tmp_path / "base")
    frozen = _cfg(steps=4, freeze_encoder=True)
    P.Pretrainer(tmp_path / "dec", [str(a), str(b)], frozen, SketchRNNConfig(),
                 torch.device("cpu"), init=start, init_source="base").run()
    after = SketchRNN.load(tmp_path / "dec").state_dict()
    before = start.state_dict()
    enc = [k for k in after if k.startswith("encoder.")]
    assert enc and all(torch.equal(after[k], before[k]) for k in enc)
    assert not all(torch.equal(after[k], before[k]) for k in after if k.startswith("decoder."))
    assert P.load_settings(tmp_path / "dec")[1].freeze_encoder
    # resumed, the encoder stays frozen and the run is the uninterrupted one
    P.Pretrainer(tmp_path / "straight", [str(a), str(b)], _cfg(steps=6, freeze_encoder=True),
                 SketchRNNConfig(), torch.device("cpu"), init=start, init_source="x").run()
    P.resume_pretrain(tmp_path / "dec", steps=6)
    ws, wd = _weights(tmp_path / "straight"), _weights(tmp_path / "dec")
    assert all(torch.equal(ws[k], wd[k]) for k in ws)
    assert all(torch.equal(wd[f"model.{k}"], before[k]) for k in enc)
    unconditional = replace(TINY, conditional=False)
    with pytest.raises(InputError, match="--freeze-encoder: the model has no encoder"):
        P.pretrain(tmp_path / "u", "shapes", _cfg(steps=1, freeze_encoder=True), unconditional,
                   splits=tiny_splits)


def test_init_adds_class_heads_that_start_at_zero(tmp_path) -> None:
    a, _, _ = _labelled_files(tmp_path)
    P.pretrain(tmp_path / "base", str(a), _cfg(steps=2), TINY)
    start = SketchRNN.load(tmp_path / "base")
    run = P.Pretrainer(tmp_path / "heads", str(a), _cfg(steps=3),
                       SketchRNNConfig(class_head_rank=2), torch.device("cpu"), init=start,
                       init_source="base")
    assert run.model_config.class_head_rank == 2 and run.model.decoder.class_head is not None
    # step 0 is the init model: its weights, and heads whose correction is zero
    shared = {k: v for k, v in run.model.state_dict().items() if "class_head" not in k}
    assert all(torch.equal(v, start.state_dict()[k]) for k, v in shared.items())
    x = torch.zeros(2, 4, 5)
    x[..., 2] = 1.0
    lab = torch.tensor([0, 1])
    cond = start.condition(torch.zeros(2, 4), lab)
    run.model.eval()
    start.eval()
    assert torch.allclose(run.model.decode(x, cond, labels=lab)[0], start.decode(x, cond)[0])
    run.run()
    trained = SketchRNN.load(tmp_path / "heads")
    assert trained.config.class_head_rank == 2
    assert torch.count_nonzero(trained.decoder.class_head.b) > 0
    again = P.resume_pretrain(tmp_path / "heads", steps=4)
    assert again.step == 4
    P.Pretrainer(tmp_path / "straight", str(a), _cfg(steps=4), SketchRNNConfig(class_head_rank=2),
                 torch.device("cpu"), init=start, init_source="base").run()
    ws, wr = _weights(tmp_path / "straight"), _weights(tmp_path / "heads")
    assert all(torch.equal(ws[k], wr[k]) for k in ws)  # resumed = uninterrupted, bit for bit
    with pytest.raises(InputError, match="already has class heads"):
        P.Pretrainer(tmp_path / "x", str(a), _cfg(), SketchRNNConfig(class_head_rank=3),
                     torch.device("cpu"), init=trained, init_source="heads")


def test_cli_init_and_repeated_data(runner, tmp_path) -> None:
    a, b, _ = _labelled_files(tmp_path)
    P.pretrain(tmp_path / "base", str(a), _cfg(steps=2), TINY)
    result = runner.invoke(app, ["pretrain", "--data", str(a), "--data", str(b), "--init",
                                 str(tmp_path / "base"), "--batch-size", "10", "--steps", "2",
                                 "-o", str(tmp_path / "more")])
    assert result.exit_code == 0, result.stderr
    settings = (tmp_path / "more" / P.SETTINGS_FILE).read_text()
    assert str(b) in settings and '"init"' in settings
    assert not P.load_settings(tmp_path / "more")[1].freeze_encoder
    frozen = runner.invoke(app, ["pretrain", "--data", str(a), "--init", str(tmp_path / "base"),
                                 "--freeze-encoder", "--batch-size", "10", "--steps", "1",
                                 "-o", str(tmp_path / "frozen")])
    assert frozen.exit_code == 0, frozen.stderr
    assert P.load_settings(tmp_path / "frozen")[1].freeze_encoder
    meta = SketchRNN.load(tmp_path / "more")
    assert meta.config.dec_rnn_size == TINY.dec_rnn_size
    line = _one_line_error(runner.invoke(app, [
        "pretrain", "--data", str(a), "--init", str(tmp_path / "base"), "--dec-rnn-size", "32",
        "-o", str(tmp_path / "x")]))
    assert "--init" in line and "--dec-rnn-size" in line
    line = _one_line_error(runner.invoke(app, [
        "pretrain", "--data", str(a), "--init", str(tmp_path / "nothing"), "-o",
        str(tmp_path / "y")]))
    assert "nothing" in line
    heads = runner.invoke(app, ["pretrain", "--data", str(a), "--init", str(tmp_path / "base"),
                                "--class-head-rank", "2", "--batch-size", "10", "--steps", "1",
                                "-o", str(tmp_path / "heads")])
    assert heads.exit_code == 0, heads.stderr
    assert SketchRNN.load(tmp_path / "heads").config.class_head_rank == 2
    unlabelled = runner.invoke(app, [
        "pretrain", "--data", "shapes", "--class-head-rank", "2", "--doodles-train", "20",
        "-o", str(tmp_path / "z")])
    assert unlabelled.exit_code == 2 and "Traceback" not in unlabelled.stderr
    assert "--class-head-rank" in unlabelled.stderr.strip().splitlines()[-1]
    line = _one_line_error(runner.invoke(app, [
        "pretrain", "--data", str(a), "--class-head-rank", "-1", "-o", str(tmp_path / "w")]))
    assert "class_head_rank" in line
    more = runner.invoke(app, ["pretrain", "--resume", str(tmp_path / "more"), "--steps", "3"])
    assert more.exit_code == 0, more.stderr
    assert "step 3/3" in more.stdout
    line = _one_line_error(runner.invoke(app, ["pretrain", "--resume", str(tmp_path / "more"),
                                               "--init", "default"]))
    assert "--init" in line


# --------------------------------------------------------------------------- the asset


def test_embedded_default_loads_and_is_small() -> None:
    files = [p for p in ASSET.rglob("*") if p.is_file()]
    assert files, f"no embedded model at {ASSET}"
    assert sum(p.stat().st_size for p in files) < 5 * 1024 * 1024
    model = SketchRNN.load(ASSET)
    c = model.config
    assert c.conditional and model.encoder is not None, "a full VAE: the env needs the encoder"
    assert c.scale_factor > 1
    from vinci_cli.model.store import load_model

    default = load_model("default")
    assert default.config == c
