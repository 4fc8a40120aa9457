"""The stroke-sequence recogniser, int8 weights, and ensembles (`vinci recogniser combine`)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from test_recogniser import CLASSES, TINY_NET, _toy_config, _toy_data
from typer.testing import CliRunner

from vinci_cli.cli import app
from vinci_cli.creativity import recogniser_train as rt
from vinci_cli.creativity.recogniser import (
    INT8_SCALE,
    Ensemble,
    Recogniser,
    RecogniserNet,
    init_weights,
    pack_weights,
    unpack_weights,
)
from vinci_cli.creativity.recogniser_ensemble import combine
from vinci_cli.creativity.sequence_net import (
    FEATURES,
    SequenceConfig,
    SequenceNet,
    collate,
    input_sequence,
    input_sequences,
)
from vinci_cli.errors import InputError, ModelFormatError
from vinci_cli.seeding import torch_generator
from vinci_cli.sketch.labelled import save_labelled
from vinci_cli.sketch.strokes import polylines_to_stroke3

TINY_SEQ = SequenceConfig(max_len=40, channels=(4, 4, 6), hidden=5)


def _seq(seed: int = 0, n_out: int = len(CLASSES) + 1) -> SequenceNet:
    net = SequenceNet(TINY_SEQ, n_out)
    init_weights(net, torch_generator(seed))
    return net


def _square() -> list[np.ndarray]:
    return [np.array([[0, 0], [100, 0], [100, 100], [0, 100], [0, 0]], dtype=float)]


# ----------------------------------------------------------------------------- input


def test_sequence_rows_are_quickdraw_points_in_drawing_order() -> None:
    lines = [np.array([[0.0, 0.0], [10.0, 0.0]]), np.array([[0.0, 20.0], [0.0, 40.0]])]
    rows = input_sequence(lines, SequenceConfig())
    assert rows.shape == (4, FEATURES) and rows.dtype == np.float32
    # Quick, Draw! style: the longer side (40) becomes 255, aligned to the top-left
    assert np.allclose(rows[:, 0], np.round(np.array([0, 10, 0, 0]) * 255 / 40) / 255 - 0.5)
    assert np.allclose(rows[:, 1], np.array([0, 0, 128, 255]) / 255 - 0.5, atol=1e-6)
    assert rows[:, 4].tolist() == [1, 0, 1, 0]  # a stroke's first point
    assert rows[:, 5].tolist() == [1, 1, 1, 1]  # valid
    assert np.allclose(rows[1:, 2:4], np.diff(rows[:, :2], axis=0) * 4.0)
    assert np.allclose(rows[0, 2:4], 0)
    # scale and position of the drawing do not matter
    moved = [p * 3 + 7 for p in lines]
    assert np.allclose(input_sequence(moved, SequenceConfig()), rows)


def test_sequence_rows_are_cut_at_max_len_and_an_empty_drawing_has_one_row() -> None:
    zigzag = [np.column_stack([np.arange(300) * 3.0, (np.arange(300) % 2) * 300.0])]
    assert len(input_sequence(zigzag, SequenceConfig())) == 160  # the default max_len
    assert len(input_sequence(zigzag, SequenceConfig(max_len=50))) == 50
    empty = input_sequence([], SequenceConfig())
    assert empty.shape == (1, FEATURES) and empty[0, 5] == 1 and not empty[0, :5].any()
    batch = collate([empty, input_sequence(zigzag, SequenceConfig(max_len=50))])
    assert batch.shape == (2, 50, FEATURES) and batch[0, 1:].sum() == 0


def test_a_drawings_logits_do_not_depend_on_its_batch() -> None:
    net = _seq().eval()
    short = polylines_to_stroke3(_square())
    t = np.linspace(0, 6, 60)
    long = polylines_to_stroke3([np.column_stack([t * 20, np.sin(t) * 50])])
    alone = net(torch.from_numpy(input_sequences([short], TINY_SEQ)))
    together = net(torch.from_numpy(input_sequences([short, long], TINY_SEQ)))
    assert torch.allclose(alone[0], together[0], atol=1e-5)


def test_sequence_config_is_checked() -> None:
    for bad in ({"max_len": 1}, {"channels": (4, 4)}, {"hidden": 0}, {"dropout": 1.0}):
        with pytest.raises(InputError):
            SequenceConfig(**bad)


# ----------------------------------------------------------------------------- files


def test_a_sequence_recogniser_round_trips_as_format_2(tmp_path: Path) -> None:
    rec = Recogniser(_seq(), CLASSES, 1.3, 0.4)
    rec.save(tmp_path / "s")
    doc = json.loads((tmp_path / "s" / "config.json").read_text())
    assert doc["format_version"] == 2 and doc["network"]["kind"] == "sequence"
    again = Recogniser.load(tmp_path / "s")
    sketches = [polylines_to_stroke3(_square())]
    assert isinstance(again.net, SequenceNet)
    assert np.allclose(again.logits(sketches), rec.logits(sketches), atol=0.02)  # float16
    with pytest.raises(InputError, match="no raster network"):
        _ = again.config


def test_int8_weights_are_half_the_size_and_close(tmp_path: Path) -> None:
    cnn = RecogniserNet(TINY_NET, len(CLASSES) + 1)
    init_weights(cnn, torch_generator(1))
    rec = Recogniser(Ensemble([cnn, _seq()]), CLASSES, 1.0, 0.5)
    rec.save(tmp_path / "h")
    rec.save(tmp_path / "q", "int8")
    stored = {k for k in (tmp_path / "q" / "model.safetensors").read_bytes().split(b'"')
              if k.endswith(INT8_SCALE.encode())}
    assert stored  # scales are stored beside the int8 codes
    state = rec.net.state_dict()
    back = unpack_weights(pack_weights(state, "int8"))
    for k, v in state.items():
        if v.is_floating_point() and v.dim() >= 2:
            row_max = v.reshape(len(v), -1).abs().amax(dim=1)
            err = (back[k] - v).reshape(len(v), -1).abs().amax(dim=1)
            assert torch.all(err <= row_max / 254 + 1e-7), k
    sketches = [polylines_to_stroke3(_square()), polylines_to_stroke3(_square()[::-1])]
    q = Recogniser.load(tmp_path / "q")
    assert np.allclose(q.logits(sketches), rec.logits(sketches), atol=0.05)
    with pytest.raises(InputError, match="weights"):
        rec.save(tmp_path / "x", "int4")


def test_bad_networks_and_weights_are_format_errors(tmp_path: Path) -> None:
    rec = Recogniser(_seq(), CLASSES, 1.0, 0.5)
    rec.save(tmp_path / "s", "int8")
    cfg = tmp_path / "s" / "config.json"
    good = json.loads(cfg.read_text())
    for network, match in (({"kind": "tree"}, "kind"),
                           ({"kind": "ensemble", "members": [{"kind": "ensemble",
                                                              "members": []}]}, "kind"),
                           ({"kind": "sequence", "width": 3}, "unknown")):
        cfg.write_text(json.dumps({**good, "network": network}))
        with pytest.raises(ModelFormatError, match=match):
            Recogniser.load(tmp_path / "s")
    cfg.write_text(json.dumps({**good, "format_version": 1}))
    with pytest.raises(ModelFormatError, match="format_version 2"):
        Recogniser.load(tmp_path / "s")
    with pytest.raises(ValueError, match="one scale a row"):
        unpack_weights({"w": torch.zeros(3, 2, dtype=torch.int8),
                        "w" + INT8_SCALE: torch.ones(2)})
    with pytest.raises(ValueError, match="without weights"):
        unpack_weights({"v" + INT8_SCALE: torch.ones(2)})


# ----------------------------------------------------------------------------- training


def _seq_config(**kw) -> rt.TrainConfig:
    return rt.TrainConfig(**{**_toy_config().__dict__, "network": "sequence",
                             "sequence": TINY_SEQ, "grad_clip": 1.0, **kw})


def test_a_sequence_recogniser_trains_seeded_and_resumes_exactly(tmp_path: Path) -> None:
    data, neg = _toy_data(tmp_path)
    a = rt.train(data, neg, tmp_path / "a", _seq_config())
    assert isinstance(a.net, SequenceNet)
    loaded = Recogniser.load(tmp_path / "a")
    assert loaded.metadata["training"]["config"]["network"] == "sequence"
    assert loaded.metadata["training"]["config"]["grad_clip"] == 1.0
    again = rt.train(data, neg, tmp_path / "again", _seq_config())
    assert all(torch.equal(x, y) for x, y in zip(a.net.state_dict().values(),
                                                  again.net.state_dict().values(), strict=True))

    class Stop(Exception):
        pass

    def stop_after_first_epoch(p: rt.Progress) -> None:
        if p.valid is not None and p.epoch == 1:
            raise Stop

    with pytest.raises(Stop):
        rt.train(data, neg, tmp_path / "b", _seq_config(), on_progress=stop_after_first_epoch)
    b = rt.train(data, neg, tmp_path / "b", _seq_config(), resume=True)
    assert all(torch.equal(x, y) for x, y in zip(a.net.state_dict().values(),
                                                  b.net.state_dict().values(), strict=True))
    assert b.temperature == a.temperature and b.threshold == a.threshold


def test_grad_clip_changes_the_training_and_is_checked(tmp_path: Path) -> None:
    data, neg = _toy_data(tmp_path)
    clipped = rt.train(data, neg, tmp_path / "c", _seq_config(grad_clip=1e-3, epochs=1))
    free = rt.train(data, neg, tmp_path / "f", _seq_config(grad_clip=0.0, epochs=1))
    assert not all(torch.equal(x, y) for x, y in zip(
        clipped.net.state_dict().values(), free.net.state_dict().values(), strict=True))
    with pytest.raises(InputError, match="grad_clip"):
        _seq_config(grad_clip=-1.0)
    with pytest.raises(InputError, match="network"):
        _seq_config(network="transformer")


# ----------------------------------------------------------------------------- ensembles


def _members(tmp_path: Path):
    data, neg = _toy_data(tmp_path)
    cnn = rt.train(data, neg, tmp_path / "cnn", _toy_config())
    seq = rt.train(data, neg, tmp_path / "seq", _seq_config())
    return data, neg, cnn, seq


def test_an_ensembles_logits_are_its_members_log_probabilities_summed(tmp_path: Path) -> None:
    data, neg, cnn, seq = _members(tmp_path)
    rec = combine([cnn, seq], ["cnn", "seq"], data, neg)
    sketches = data.valid.sketches
    want = (torch.from_numpy(cnn.logits(sketches)).log_softmax(1)
            + torch.from_numpy(seq.logits(sketches)).log_softmax(1)).numpy()
    assert np.allclose(rec.logits(sketches), want, atol=1e-5)
    assert rec.temperature > 0 and 0 <= rec.threshold <= 1
    assert rec.metadata["held_out_negatives"] == list(neg.split.held_out)
    names = [m["name"] for m in rec.metadata["training"]["members"]]
    assert names == ["cnn", "seq"]
    rec.save(tmp_path / "ens", "int8")
    loaded = Recogniser.load(tmp_path / "ens")
    assert isinstance(loaded.net, Ensemble) and len(loaded.net.members) == 2
    assert loaded.config == cnn.config  # the raster member's shape
    assert np.allclose(loaded.probabilities(sketches), rec.probabilities(sketches), atol=0.05)
    with pytest.raises(InputError, match="at least 2"):
        combine([cnn], ["cnn"], data, neg)
    with pytest.raises(InputError, match="ensemble already"):
        combine([rec, cnn], ["ens", "cnn"], data, neg)


def test_members_must_share_classes_and_split(tmp_path: Path) -> None:
    data, neg, cnn, seq = _members(tmp_path)
    other = Recogniser(seq.net, ("a", "b", "c"), 1.0, 0.5, dict(seq.metadata))
    with pytest.raises(InputError, match="other: its classes"):
        combine([cnn, other], ["cnn", "other"], data, neg)
    moved = Recogniser(seq.net, CLASSES, 1.0, 0.5,
                       {**seq.metadata, "held_out_negatives": ["x", "y"]})
    with pytest.raises(InputError, match="moved: its held out negatives"):
        combine([cnn, moved], ["cnn", "moved"], data, neg)
    bare = Recogniser(seq.net, CLASSES, 1.0, 0.5)
    with pytest.raises(InputError, match="bare"):
        combine([bare, cnn], ["bare", "cnn"], data, neg)


def test_recogniser_combine_cli_and_its_bad_input(tmp_path: Path, runner: CliRunner) -> None:
    data, _neg, _cnn, _seq_rec = _members(tmp_path)
    npz = tmp_path / "toy.npz"
    save_labelled(npz, data)
    qd = tmp_path / "qd"
    base = ["recogniser", "combine", str(tmp_path / "cnn"), str(tmp_path / "seq"),
            "--data", str(npz), "--negatives", str(qd)]
    result = runner.invoke(app, [*base, "-o", str(tmp_path / "ens"), "--weights", "int8"])
    assert result.exit_code == 0, result.output
    assert "ensemble of 2" in result.stderr
    assert isinstance(Recogniser.load(tmp_path / "ens").net, Ensemble)
    cases = {
        "one": (["recogniser", "combine", str(tmp_path / "cnn"), "--data", str(npz),
                 "--negatives", str(qd), "-o", str(tmp_path / "o1")], "at least 2"),
        "weights": ([*base, "-o", str(tmp_path / "o2"), "--weights", "int4"], "--weights"),
        "missing": ([*base[:2], str(tmp_path / "nope"), *base[3:], "-o", str(tmp_path / "o3")],
                    "nope"),
        "taken": ([*base, "-o", str(tmp_path / "ens")], "ens"),
        "threads": ([*base, "-o", str(tmp_path / "o4"), "--threads", "0"], "--threads"),
    }
    for name, (args, want) in cases.items():
        result = runner.invoke(app, args)
        assert result.exit_code == 2, (name, result.output)
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and want in lines[0], (name, lines)


def test_recogniser_train_network_sequence_end_to_end(tmp_path: Path, runner: CliRunner) -> None:
    data, _neg = _toy_data(tmp_path)
    npz = tmp_path / "toy.npz"
    save_labelled(npz, data)
    qd = tmp_path / "qd90"  # the CLI holds out 60 negative classes and validates on 20
    qd.mkdir()
    rng = np.random.default_rng(0)
    for k in range(90):
        xs, ys = rng.integers(0, 255, 5).tolist(), rng.integers(0, 255, 5).tolist()
        (qd / f"neg {k}.ndjson").write_text(json.dumps({"word": f"n{k}",
                                                        "drawing": [[xs, ys]]}) + "\n")
    result = runner.invoke(app, ["recogniser", "train", "--data", str(npz), "--negatives",
                                 str(qd), "-o", str(tmp_path / "seq"),
                                 "--network", "sequence", "--grad-clip", "1", "--epochs", "1",
                                 "--per-class", "3", "--seed", "1"])
    assert result.exit_code == 0, result.output
    rec = Recogniser.load(tmp_path / "seq")
    assert isinstance(rec.net, SequenceNet) and rec.classes == CLASSES
    doc = json.loads((tmp_path / "seq" / "config.json").read_text())
    assert doc["format_version"] == 2 and doc["training"]["config"]["network"] == "sequence"
    out = runner.invoke(app, ["classify", str(npz.with_suffix(".json")), "--recogniser",
                              str(tmp_path / "seq")])
    assert out.exit_code == 2  # no such sketch file: one line naming it
    sketch = tmp_path / "s.json"
    sketch.write_text(json.dumps({"strokes": polylines_to_stroke3(_square()).tolist()}))
    out = runner.invoke(app, ["classify", str(sketch), "--recogniser", str(tmp_path / "seq"),
                              "--json"])
    assert out.exit_code == 0, out.output
    assert json.loads(out.stdout.splitlines()[0])["class"] in (*CLASSES, "none")
