"""The latent bank: posterior means a VAE draws z from instead of the prior."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from vinci_cli.cli import app
from vinci_cli.errors import ModelFormatError
from vinci_cli.model import latents as L
from vinci_cli.model.classes import bind_class, bind_mean_class
from vinci_cli.model.pretrain_data import pad_batch
from vinci_cli.model.sampling import sample
from vinci_cli.model.sketch_rnn import SketchRNN, SketchRNNConfig
from vinci_cli.seeding import make_rng, torch_generator
from vinci_cli.sketch.labelled import LabelledSet, LabelledSplit, save_labelled

CLASSES = ("cat", "dog", "pig")


def tiny(classes: tuple[str, ...] = CLASSES) -> SketchRNN:
    cfg = SketchRNNConfig(enc_rnn_size=8, dec_rnn_size=12, z_size=4, num_mixture=3,
                          classes=classes, class_size=3, max_seq_len=20)
    return SketchRNN(cfg, generator=torch.Generator().manual_seed(1))


def drawings(n: int, seed: int = 0) -> list[np.ndarray]:
    rng = make_rng(seed)
    out = []
    for _ in range(n):
        k = int(rng.integers(3, 9))
        s = np.zeros((k, 3), np.float32)
        s[:, :2] = rng.normal(0, 8, (k, 2))
        s[-1, 2] = 1
        out.append(s)
    return out


def labelled(n_per_class: int = 5) -> LabelledSet:
    sk = drawings(3 * n_per_class)
    lab = np.arange(len(sk)) % 3
    return LabelledSet(CLASSES, LabelledSplit(sk, lab), LabelledSplit(sk[:3], lab[:3]),
                       LabelledSplit([], np.zeros(0, np.int64)))


def test_codes_are_the_encoders_posterior_means() -> None:
    model = tiny()
    sk = drawings(6)
    bank = L.fit_latents(model, sk, [0, 1, 2, 0, 1, 2], batch=4)
    assert model.training  # restored; the codes were taken without recurrent dropout
    model.eval()
    for i, s in enumerate(sk):
        x = s.copy()
        x[:, :2] /= model.config.scale_factor
        b = pad_batch([x], len(x) + 1)
        mu = model.encode(torch.from_numpy(b.x5), torch.from_numpy(b.lengths)).mu[0]
        assert np.allclose(bank.codes[i], mu.detach().numpy(), atol=1e-5)
    assert bank.labels.tolist() == [0, 1, 2, 0, 1, 2]
    with pytest.raises(ValueError, match="class of every drawing"):
        L.fit_latents(model, sk, None)


def test_fit_from_labelled_takes_per_class_drawings_of_each_class() -> None:
    model = tiny()
    bank = L.fit_from_labelled(model, labelled(5), 2, make_rng(0))
    assert sorted(bank.labels.tolist()) == [0, 0, 1, 1, 2, 2]
    other = tiny(("pig", "cat", "dog"))  # matched by name, not by position
    b2 = L.fit_from_labelled(other, labelled(5), 9, make_rng(0))
    assert np.bincount(b2.labels).tolist() == [5, 5, 5]
    with pytest.raises(ValueError, match="no drawings of the model's classes"):
        L.fit_from_labelled(tiny(("cat", "cow", "dog")), labelled(5), 2, make_rng(0))


def test_sampling_decodes_a_code_of_the_drawings_class(monkeypatch: pytest.MonkeyPatch) -> None:
    model = tiny()
    codes = np.array([[k * 10 + j, 0, 0, 0] for k in range(3) for j in range(4)], np.float32)
    model.latents = L.LatentBank(codes, np.repeat(np.arange(3), 4))
    seen: list[torch.Tensor] = []
    real = model.initial_state
    monkeypatch.setattr(model, "initial_state",
                        lambda z, n: (seen.append(z.clone()), real(z, n))[1])
    labels = [2, 0, 1, 2, 2, 0, 1, 1]
    a = sample(model, 8, labels=labels, generator=torch_generator(3))
    z = seen[-1][:, :4]
    for row, k in zip(z, labels, strict=True):
        assert int(row[0]) // 10 == k and row[1:].abs().sum() == 0
    b = sample(model, 8, labels=labels, generator=torch_generator(3))
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    # row 0 of a batch is a batch of one with the same seed (per-row noise, as before);
    # equal up to float rounding: BLAS may sum a batch of one in another order (seen on
    # one CPU: the last bit of an offset)
    one = sample(model, 1, labels=[2], generator=torch_generator(3))
    assert one[0].shape == a[0].shape and np.allclose(one[0], a[0], rtol=0, atol=1e-5)
    model.latents = None
    prior = sample(model, 8, labels=labels, generator=torch_generator(3))
    assert not all(np.array_equal(x, y) for x, y in zip(a, prior, strict=True))


def test_bound_models_keep_their_class_codes() -> None:
    model = tiny()
    model.latents = L.fit_latents(model, drawings(6), [0, 1, 2, 0, 1, 2])
    dog = bind_class(model, "dog")
    assert dog.latents is not None and dog.latents.labels is None
    assert np.array_equal(dog.latents.codes, model.latents.codes[[1, 4]])
    assert len(bind_mean_class(model).latents.codes) == 6
    model.latents = None
    assert bind_class(model, 0).latents is None


def test_bank_saves_loads_and_a_stale_bank_is_removed(tmp_path: Path) -> None:
    model = tiny()
    model.latents = L.fit_latents(model, drawings(6), [0, 1, 2, 0, 1, 2])
    model.save(tmp_path / "m")
    back = SketchRNN.load(tmp_path / "m")
    assert np.allclose(back.latents.codes, model.latents.codes, atol=1e-3)  # float16
    assert np.array_equal(back.latents.labels, model.latents.labels)
    model.latents = None
    model.save(tmp_path / "m")
    assert not (tmp_path / "m" / L.LATENTS_FILE).exists()
    assert SketchRNN.load(tmp_path / "m").latents is None


@pytest.mark.parametrize("case", ["z-size", "missing-class", "garbage"])
def test_a_bad_bank_is_a_format_error_naming_the_file(case: str, tmp_path: Path) -> None:
    model = tiny()
    model.save(tmp_path / "m")
    path = tmp_path / "m" / L.LATENTS_FILE
    if case == "garbage":
        path.write_bytes(b"not safetensors")
    else:
        codes = np.zeros((3, 5 if case == "z-size" else 4), np.float32)
        labels = np.array([0, 1, 2] if case == "z-size" else [0, 1, 1])
        L.save_latents(tmp_path / "m", L.LatentBank(codes, labels))
    with pytest.raises(ModelFormatError, match=r"latents\.safetensors"):
        SketchRNN.load(tmp_path / "m")


def test_cli_pretrain_latents_writes_the_bank_beside_unchanged_weights(
        tmp_path: Path, runner: CliRunner) -> None:
    model = tiny()
    model.save(tmp_path / "m")
    weights = (tmp_path / "m" / "model.safetensors").read_bytes()
    save_labelled(tmp_path / "set.npz", labelled(5))
    result = runner.invoke(app, ["pretrain-latents", "--model", str(tmp_path / "m"),
                                 "--data", str(tmp_path / "set.npz"), "--per-class", "3"])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "m" / "model.safetensors").read_bytes() == weights
    back = SketchRNN.load(tmp_path / "m")
    assert np.bincount(back.latents.labels).tolist() == [3, 3, 3]
    assert back.metadata["latents"]["per_class"] == 3
    for extra, want in ([["--per-class", "0"], "--per-class"], [["--split", "dev"], "--split"]):
        bad = runner.invoke(app, ["pretrain-latents", "--model", str(tmp_path / "m"),
                                  "--data", str(tmp_path / "set.npz"), *extra])
        assert bad.exit_code == 2
        lines = bad.stderr.strip().splitlines()
        assert len(lines) == 1 and want in lines[0]
    decoder_only = SketchRNN(SketchRNNConfig(dec_rnn_size=8, num_mixture=2, conditional=False))
    decoder_only.save(tmp_path / "d")
    bad = runner.invoke(app, ["pretrain-latents", "--model", str(tmp_path / "d"),
                              "--data", str(tmp_path / "set.npz")])
    assert bad.exit_code == 2 and "decoder-only" in bad.stderr
