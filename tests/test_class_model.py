"""Class-conditional Sketch-RNN: fused LSTM, class binding, labelled data, distillation."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from vinci_cli.creativity.subjects import DEFAULT_GUIDANCE
from vinci_cli.errors import DataFormatError
from vinci_cli.model import lstm
from vinci_cli.model.classes import all_classes, bind_class, bind_mean_class
from vinci_cli.model.mixture import guide_logits, split_output
from vinci_cli.model.sampling import sample
from vinci_cli.model.scoring import sketch_nll
from vinci_cli.model.sketch_rnn import SketchRNN, SketchRNNConfig
from vinci_cli.sketch.labelled import (
    LabelledSet,
    LabelledSplit,
    is_labelled_file,
    load_labelled,
    save_labelled,
)

CLASSES = ("cat", "dog", "pig")


def tiny(keep: float = 1.0, classes: tuple[str, ...] = CLASSES) -> SketchRNN:
    cfg = SketchRNNConfig(enc_rnn_size=8, dec_rnn_size=12, z_size=4, num_mixture=3,
                          recurrent_dropout_keep_prob=keep, classes=classes, class_size=3,
                          max_seq_len=20)
    return SketchRNN(cfg, generator=torch.Generator().manual_seed(1))


def batch() -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(2)
    x5 = torch.zeros(4, 9, 5)
    x5[..., :2] = torch.randn(4, 9, 2, generator=g)
    x5[..., 2] = 1.0
    return x5, torch.tensor([9, 5, 3, 7]), torch.tensor([0, 2, 1, 1])


def test_fused_sequence_equals_the_step_loop(monkeypatch: pytest.MonkeyPatch) -> None:
    model = tiny()
    model.train()
    x5, lengths, labels = batch()
    fused = model.losses(x5, lengths, torch.Generator().manual_seed(3), labels=labels)
    grads_fused = torch.autograd.grad(fused.recon + fused.kl, list(model.parameters()))
    monkeypatch.setattr(lstm.LSTMCell, "fusable", property(lambda self: False))
    stepped = model.losses(x5, lengths, torch.Generator().manual_seed(3), labels=labels)
    grads_step = torch.autograd.grad(stepped.recon + stepped.kl, list(model.parameters()))
    assert torch.allclose(fused.recon, stepped.recon, atol=1e-5)
    assert torch.allclose(fused.kl, stepped.kl, atol=1e-6)
    for a, b in zip(grads_fused, grads_step, strict=True):
        assert torch.allclose(a, b, atol=1e-5)


def test_recurrent_dropout_is_not_fused() -> None:
    model = tiny(keep=0.9)
    model.train()
    assert not model.decoder.cell.fusable
    model.eval()
    assert model.decoder.cell.fusable


def test_class_conditioning_changes_the_output() -> None:
    model = tiny()
    model.eval()
    x5, lengths, _ = batch()
    a = model(x5, lengths, sample_z=False, labels=torch.zeros(4, dtype=torch.long)).output
    b = model(x5, lengths, sample_z=False, labels=torch.full((4,), 2)).output
    assert not torch.allclose(a, b)
    with pytest.raises(ValueError, match="class labels"):
        model(x5, lengths)


def test_bound_class_model_equals_the_class_model() -> None:
    model = tiny()
    model.eval()
    x5, lengths, _ = batch()
    for k in range(len(CLASSES)):
        bound = bind_class(model, CLASSES[k])
        assert bound.config.classes == ()
        assert bound.metadata["class"] == CLASSES[k]
        want = model(x5, lengths, sample_z=False, labels=torch.full((4,), k)).output
        got = bound(x5, lengths, sample_z=False).output
        assert torch.allclose(want, got, atol=1e-5)
    with pytest.raises(ValueError, match="unknown class 'cow'"):
        bind_class(model, "cow")


def test_bound_models_sample_and_score() -> None:
    model = tiny()
    bound = all_classes(model)
    sketches = sample(bound[0], 3, generator=torch.Generator().manual_seed(0), max_len=15)
    assert len(sketches) == 3
    nll = sketch_nll(bound, sketches)
    assert nll.shape == (3, 3) and np.isfinite(nll).all()


def test_a_class_models_bank_shares_its_matrices_and_scores_alike() -> None:
    from vinci_cli.model.scoring import IncrementalScorer, ScoringBank

    bound = all_classes(tiny())
    sketches = sample(bound[1], 4, generator=torch.Generator().manual_seed(2), max_len=15)
    shared, stacked = ScoringBank(bound), ScoringBank(bound, share_matrices=False, max_stack=2)
    assert len(shared.groups) == 1 and shared.groups[0].w.shape[0] == 1
    assert len(stacked.groups) == 2
    np.testing.assert_allclose(shared.nll(sketches), stacked.nll(sketches), rtol=1e-12)
    # models that differ in their matrices are never shared
    other = tiny(classes=("cat", "dog", "pig"))
    other.decoder.cell.weight_hh.data.mul_(0.5)
    mixed = ScoringBank([bound[0], bind_class(other, 0)])
    assert [g.w.shape[0] for g in mixed.groups] == [2]
    # the row-by-row scorer reads the shared group the same way
    inc, first = IncrementalScorer(bound, dtype=torch.float64), sketches[0]
    total = sum(inc.score(row)[:, 0] for row in first) + inc.end_nll()[:, 0]
    np.testing.assert_allclose(total / (len(first) + 1), shared.nll([first])[:, 0], rtol=1e-9)
    # the bank keeps copies, not the models: the bound class models can be freed
    import gc
    import weakref

    refs = [weakref.ref(m) for m in bound]
    del bound, inc, stacked, mixed
    gc.collect()
    assert all(r() is None for r in refs) and len(shared) == 3
    assert np.isfinite(shared.nll(sketches)).all()


def test_class_config_round_trips(tmp_path) -> None:
    model = tiny()
    model.save(tmp_path / "m")
    back = SketchRNN.load(tmp_path / "m")
    assert back.config.classes == CLASSES
    assert back.config == model.config
    with pytest.raises(ValueError, match="conditional"):
        SketchRNNConfig(conditional=False, classes=("a",))
    with pytest.raises(ValueError, match="distinct"):
        SketchRNNConfig(classes=("a", "a"))


def _set() -> LabelledSet:
    rng = np.random.default_rng(0)
    def split(n: int) -> LabelledSplit:
        sk = [np.c_[rng.normal(size=(k, 2)), np.r_[np.zeros(k - 1), 1]].astype(np.float32)
              for k in rng.integers(2, 9, size=n)]
        return LabelledSplit(sk, rng.integers(0, 3, size=n).astype(np.int64))
    return LabelledSet(CLASSES, split(12), split(4), split(0))


def test_labelled_set_round_trips(tmp_path) -> None:
    data = _set()
    path = save_labelled(tmp_path / "d.npz", data)
    assert is_labelled_file(path)
    back = load_labelled(path)
    assert back.classes == CLASSES
    for name in ("train", "valid", "test"):
        a, b = data.split(name), back.split(name)
        assert np.array_equal(a.labels, b.labels)
        assert all(np.array_equal(x, y) for x, y in zip(a.sketches, b.sketches, strict=True))


def test_labelled_set_rejects_bad_files(tmp_path) -> None:
    bad = tmp_path / "bad.npz"
    np.savez(bad, format=np.array("vinci-labelled"), format_version=np.array(1),
             classes=np.array(["a"]), train_rows=np.zeros((3, 3), np.float32),
             train_ends=np.array([2, 5]), train_labels=np.array([0, 0]),
             valid_rows=np.zeros((0, 3), np.float32), valid_ends=np.zeros(0, np.int64),
             valid_labels=np.zeros(0, np.int64), test_rows=np.zeros((0, 3), np.float32),
             test_ends=np.zeros(0, np.int64), test_labels=np.zeros(0, np.int64))
    with pytest.raises(DataFormatError, match="train_ends"):
        load_labelled(bad)
    assert not is_labelled_file(tmp_path / "nothing.npz")


# ----------------------------------------------------------------------------- drawing


def _saved(tmp_path) -> str:
    model = tiny()
    model.save(tmp_path / "classy")
    return str(tmp_path / "classy")


def test_sample_needs_labels_for_a_class_model() -> None:
    model = tiny()
    with pytest.raises(ValueError, match="class per sketch"):
        sample(model, 2, max_len=5)
    a = sample(model, 2, labels=[0, 0], max_len=8, generator=torch.Generator().manual_seed(0))
    b = sample(model, 2, labels=[2, 2], max_len=8, generator=torch.Generator().manual_seed(0))
    assert any(not np.array_equal(x, y) for x, y in zip(a, b, strict=True))


def test_load_model_class_suffix(tmp_path) -> None:
    from vinci_cli.errors import InputError
    from vinci_cli.model.store import load_model

    spec = _saved(tmp_path)
    assert load_model(spec).config.classes == CLASSES
    bound = load_model(f"{spec}:dog")
    assert bound.config.classes == () and bound.metadata["class"] == "dog"
    with pytest.raises(InputError, match="unknown class 'cow'"):
        load_model(f"{spec}:cow")


def test_scoring_refuses_a_whole_class_model() -> None:
    with pytest.raises(ValueError, match="one class at a time"):
        sketch_nll(tiny(), [np.array([[1.0, 2.0, 1.0]], np.float32)])


def test_draw_blank_page_class_and_random_classes(runner, tmp_path) -> None:
    import json

    from vinci_cli.cli import app

    spec = _saved(tmp_path)
    out = tmp_path / "dog.json"
    res = runner.invoke(app, ["draw", "--model", spec, "--class", "dog", "-n", "3", "--seed",
                              "1", "--max-len", "12", "-o", str(out)])
    assert res.exit_code == 0, res.output
    records = json.loads(out.read_text())
    assert len(records) == 3 and all(r["word"] == "dog" for r in records)
    out2 = tmp_path / "any.json"
    res = runner.invoke(app, ["draw", "--model", spec, "-n", "6", "--seed", "1",
                              "--max-len", "12", "-o", str(out2)])
    assert res.exit_code == 0, res.output
    words = {r["word"] for r in json.loads(out2.read_text())}
    assert words <= set(CLASSES) and len(words) >= 2
    res = runner.invoke(app, ["draw", "--model", spec, "--class", "cow", "-o", str(out)])
    assert res.exit_code == 2 and "unknown class 'cow'" in res.output


def test_continuation_keeps_the_seed_rows(runner, tmp_path) -> None:
    import json

    from vinci_cli.cli import app

    spec = _saved(tmp_path)
    out = tmp_path / "c.json"
    res = runner.invoke(app, ["draw", "--model", spec, "--seed-shape", "circle", "-n", "2",
                              "--seed", "3", "--max-len", "10", "-o", str(out)])
    assert res.exit_code == 0, res.output
    from vinci_cli.sketch.shapes import seed_shape

    seed = seed_shape("circle")
    for r in json.loads(out.read_text()):
        rows = np.asarray(r["strokes"], np.float32)
        assert np.allclose(rows[: len(seed)], seed, atol=1e-4)
        assert r["word"] in CLASSES


def test_draw_a_class_to_a_plotter_file(runner, tmp_path) -> None:
    from test_plotter import parse_gcode

    from vinci_cli.cli import app
    from vinci_cli.sketch.plotter import PAPERS, PlotStyle

    spec = _saved(tmp_path)
    out = tmp_path / "dog.gcode"
    res = runner.invoke(app, ["draw", "--model", spec, "--class", "dog", "--seed", "2",
                              "--max-len", "30", "-o", str(out), "--paper", "A5"])
    assert res.exit_code == 0, res.output
    text = out.read_text()
    assert "paper A5" in text
    lines, _ = parse_gcode(text, PlotStyle().pen)
    width, height = PAPERS["A5"]
    margin = PlotStyle().margin
    for line in lines:
        assert (line[:, 0] >= margin - 1e-6).all() and (line[:, 0] <= width - margin + 1e-6).all()
        assert (line[:, 1] >= margin - 1e-6).all() and (line[:, 1] <= height - margin + 1e-6).all()


def test_a_teacher_that_never_ends_is_one_clear_error() -> None:
    from vinci_cli.errors import InputError
    from vinci_cli.model.distill import _draw

    model = SketchRNN(SketchRNNConfig(dec_rnn_size=8, num_mixture=2, max_seq_len=6,
                                      conditional=False), metadata={"name": "endless"})
    with torch.no_grad():  # the pen never ends: p3's logit far below the others
        model.decoder.output.bias[2] = -1e4
    with pytest.raises(InputError, match=r"endless: too few finished samples at "
                                         r"--temperature 0.25 \(0 of \d+ drawn"):
        _draw(model, 4, 0.25, lambda r: r, batch=8)
    kept = _draw(model, 4, 0.25, lambda r: r, batch=8, keep_unfinished=True)
    assert [len(s) for s in kept] == [6] * 4  # cut off at max_seq_len, not drawn again


def test_keeping_unfinished_samples_keeps_the_finished_ones_in_their_place() -> None:
    from vinci_cli.model.distill import _draw

    model = SketchRNN(SketchRNNConfig(dec_rnn_size=8, num_mixture=2, max_seq_len=6,
                                      conditional=False))
    with torch.no_grad():  # about half the samples end within 6 rows
        model.decoder.output.bias[2] = -1.5
    kept = _draw(model, 32, 1.0, lambda r: 100 + r, batch=32, keep_unfinished=True)
    finished = _draw(model, 32, 1.0, lambda r: 100 + r, batch=32)
    cut = [len(s) == 6 for s in kept]
    assert 0 < sum(cut) < 32  # both kinds in one round
    # the first round's finished samples are the same draws, in the same order
    first = [s for s, c in zip(kept, cut, strict=True) if not c]
    assert all(np.array_equal(a, b) for a, b in zip(first, finished, strict=False))


def _ending(model: SketchRNN) -> SketchRNN:
    """``model`` with its pen-end logit raised so that samples finish within max_seq_len,
    and its classes far apart (so that guiding away from their mean shows)."""
    with torch.no_grad():
        model.decoder.output.bias[2] = 1.0
        model.class_embedding.weight.mul_(20.0)
    return model


def test_a_drawers_own_samples_make_a_labelled_set() -> None:
    from vinci_cli.errors import InputError
    from vinci_cli.model.distill import drawer_samples

    model = _ending(tiny())
    data = drawer_samples(model, 3, guidance=[0.0, 0.0, 0.0], valid_per_class=2,
                          temperature=0.5, seed=4, batch=16)
    assert data.classes == CLASSES
    assert data.train.labels.tolist() == [0] * 3 + [1] * 3 + [2] * 3
    assert data.valid.labels.tolist() == [0, 0, 1, 1, 2, 2] and not data.test.sketches
    assert all(1 < len(s) < model.config.max_seq_len + 1 for s in data.train.sketches)
    again = drawer_samples(model, 3, guidance=[0.0, 0.0, 0.0], valid_per_class=2,
                           temperature=0.5, seed=4, batch=16)
    assert all(np.array_equal(x, y) for x, y in zip(data.train.sketches, again.train.sketches,
                                                   strict=True))  # seeded
    guided = drawer_samples(model, 3, guidance=[0.0, 4.0, 0.0], valid_per_class=2,
                            temperature=0.5, seed=4, batch=16)
    same = [np.array_equal(x, y) for x, y in zip(data.train.sketches, guided.train.sketches,
                                                 strict=True)]
    assert all(same[:3]) and all(same[6:]) and not all(same[3:6])  # only class 1 is guided
    with pytest.raises(InputError, match="2 weights for 3 classes"):
        drawer_samples(model, 3, guidance=[0.0, 0.0], temperature=0.5)
    plain = SketchRNN(SketchRNNConfig(dec_rnn_size=8, num_mixture=2, conditional=False))
    with pytest.raises(InputError, match="has no classes"):
        drawer_samples(plain, 3, guidance=[], temperature=0.5)


def test_samples_of_some_classes_merge_with_a_full_set() -> None:
    from vinci_cli.errors import InputError
    from vinci_cli.model.distill import drawer_samples
    from vinci_cli.sketch.labelled import merge_labelled

    model = _ending(tiny())
    full = drawer_samples(model, 3, guidance=[0.0, 2.0, 0.0], valid_per_class=2,
                          temperature=0.5, seed=4, batch=16)
    some = drawer_samples(model, 3, guidance=[0.0, 2.0, 0.0], valid_per_class=2,
                          temperature=0.5, seed=4, batch=16, only=[CLASSES[2], CLASSES[1]])
    assert some.classes == CLASSES  # every class named, so the sets merge
    assert some.train.labels.tolist() == [1] * 3 + [2] * 3
    assert all(np.array_equal(x, y)  # a class's samples are the full run's for that class
               for x, y in zip(some.train.sketches, full.train.sketches[3:], strict=True))
    merged = merge_labelled([full, some], ["full.npz", "some.npz"])
    assert np.bincount(merged.train.labels).tolist() == [3, 6, 6]
    with pytest.raises(InputError, match="--class zebra: not one of the 3 classes"):
        drawer_samples(model, 3, guidance=[0.0] * 3, only=["zebra"])


def test_pretrain_data_takes_teachers_or_a_drawer(runner, tmp_path) -> None:
    from vinci_cli.cli import app
    from vinci_cli.sketch.labelled import load_labelled

    model = _ending(tiny())
    model.save(tmp_path / "classy")
    spec = str(tmp_path / "classy")
    out = tmp_path / "own.npz"
    res = runner.invoke(app, ["pretrain-data", "--drawer", spec, "-o", str(out), "--per-class",
                              "2", "--valid-per-class", "1", "--temperature", "0.5"])
    assert res.exit_code == 0, res.output
    assert load_labelled(out).classes == CLASSES
    kept = tmp_path / "kept.npz"
    res = runner.invoke(app, ["pretrain-data", "--drawer", spec, "-o", str(kept), "--per-class",
                              "2", "--valid-per-class", "1", "--temperature", "0.5",
                              "--keep-unfinished"])
    assert res.exit_code == 0, res.output
    assert len(load_labelled(kept).train.sketches) == 6
    for args, msg in ((["-o", str(out)], "exactly one of --teachers DIR and --drawer"),
                      (["-o", str(out), "--drawer", spec, "--teachers", str(tmp_path)],
                       "exactly one of"),
                      (["-o", str(out), "--teachers", str(tmp_path), "--guidance", "1"],
                       "with --drawer only"),
                      (["-o", str(out), "--drawer", spec, "--class", "zebra"],
                       "--class zebra: not one of")):
        res = runner.invoke(app, ["pretrain-data", *args])
        assert res.exit_code == 2 and msg in res.output, res.output
        assert "Traceback" not in res.output


# --------------------------------------------------------------------------- class heads


def headed(rank: int = 2) -> SketchRNN:
    cfg = SketchRNNConfig(enc_rnn_size=8, dec_rnn_size=12, z_size=4, num_mixture=3,
                          recurrent_dropout_keep_prob=1.0, classes=CLASSES, class_size=3,
                          max_seq_len=20, class_head_rank=rank)
    model = SketchRNN(cfg, generator=torch.Generator().manual_seed(1))
    with torch.no_grad():  # a trained head: not the zero it starts at
        model.decoder.class_head.b.normal_(generator=torch.Generator().manual_seed(5))
        model.decoder.class_head.bias.normal_(generator=torch.Generator().manual_seed(6))
    return model


def test_class_heads_start_at_zero_and_then_change_the_output() -> None:
    fresh = SketchRNN(headed().config, generator=torch.Generator().manual_seed(1))
    assert torch.count_nonzero(fresh.decoder.class_head.b) == 0
    assert torch.count_nonzero(fresh.decoder.class_head.a) > 0
    model = headed()
    model.eval()
    x5, lengths, labels = batch()
    out = model(x5, lengths, sample_z=False, labels=labels).output
    plain = SketchRNN(model.config.__class__(**{**model.config.to_dict(), "class_head_rank": 0}),
                      init_weights=False)
    plain.load_state_dict(model.state_dict(), strict=False)
    plain.eval()
    assert not torch.allclose(out, plain(x5, lengths, sample_z=False, labels=labels).output)
    with pytest.raises(ValueError, match="class labels"):
        model.decode(torch.zeros(1, 3, 5), model.condition(torch.zeros(1, 4),
                                                           torch.tensor([0])))


def test_bound_class_equals_the_headed_class_model_step_and_sequence() -> None:
    model = headed()
    model.eval()
    x5, _, labels = batch()
    z = torch.randn(4, 4, generator=torch.Generator().manual_seed(7))
    cond = model.condition(z, labels)
    seq, _ = model.decode(x5, cond, labels=labels)
    one_step, _ = model.step_raw(x5[:, 0], model.initial_state(cond, 4), cond, labels=labels)
    assert torch.allclose(one_step, seq[:, 0], atol=1e-6)
    for b in range(4):
        bound = bind_class(model, int(labels[b]))
        assert bound.decoder.class_head is None and bound.config.class_head_rank == 0
        got, _ = bound.decode(x5[b : b + 1], z[b : b + 1])
        assert torch.allclose(got, seq[b : b + 1], atol=1e-5)
    # sampling the class model with labels equals sampling the bound one
    a = sample(model, 2, labels=1, z=z[0], generator=torch.Generator().manual_seed(3))
    c = sample(bind_class(model, 1), 2, z=z[0], generator=torch.Generator().manual_seed(3))
    assert all(np.allclose(u, v, atol=1e-4) for u, v in zip(a, c, strict=True))
    with pytest.raises(ValueError, match="one class at a time"):
        sketch_nll([model], [a[0]])


def test_class_heads_are_saved_and_loaded(tmp_path) -> None:
    model = headed(rank=3)
    model.save(tmp_path / "m")
    back = SketchRNN.load(tmp_path / "m")
    assert back.config.class_head_rank == 3
    assert all(torch.equal(v, model.state_dict()[k]) for k, v in back.state_dict().items())


def test_class_head_rank_is_checked() -> None:
    with pytest.raises(ValueError, match="class_head_rank"):
        SketchRNNConfig(class_head_rank=-1)
    assert SketchRNN(SketchRNNConfig(enc_rnn_size=8, dec_rnn_size=8, z_size=4,
                                     class_head_rank=2)).decoder.class_head is None


def test_guide_logits_is_the_guided_categorical() -> None:
    g = torch.Generator().manual_seed(3)
    y, y_free = torch.randn(4, 3 + 6 * 3, generator=g), torch.randn(4, 3 + 6 * 3, generator=g)
    assert guide_logits(y, y_free, 3, 0.0) is y
    w = 1.5
    out = split_output(guide_logits(y, y_free, 3, w), 3)
    c, u = split_output(y, 3), split_output(y_free, 3)
    for got, pc, pu in ((out.pen_logits, c.pen_logits, u.pen_logits),
                        (out.pi_logits, c.pi_logits, u.pi_logits)):
        want = torch.softmax(pc, -1) ** (1 + w) / torch.softmax(pu, -1) ** w
        assert torch.allclose(torch.softmax(got, -1), want / want.sum(-1, keepdim=True),
                              atol=1e-6)
    for name in ("mu_x", "mu_y", "log_sigma_x", "log_sigma_y", "rho"):
        assert torch.equal(getattr(out, name), getattr(c, name))


def test_guided_sampling() -> None:
    model = tiny()
    with torch.no_grad():  # classes far apart, so that guiding away from their mean shows
        model.class_embedding.weight.mul_(20.0)
    free = bind_mean_class(model)

    def draw(m, **kw):
        return sample(m, 3, max_len=15, generator=torch.Generator().manual_seed(4), **kw)

    plain = draw(bind_class(model, 1))
    assert all(np.array_equal(a, b) for a, b in
               zip(plain, draw(bind_class(model, 1), guide=free, guidance=0.0), strict=True))
    guided = draw(bind_class(model, 1), guide=free, guidance=3.0)
    assert any(len(a) != len(b) or not np.array_equal(a, b)
               for a, b in zip(plain, guided, strict=True))
    # The class model given its labels guides as its bound class does.
    same = draw(model, labels=1, guide=free, guidance=3.0)
    assert all(np.allclose(a, b, atol=1e-4) for a, b in zip(guided, same, strict=True))
    with pytest.raises(ValueError, match="guide must be a model without classes"):
        draw(bind_class(model, 1), guide=model, guidance=1.0)
    with pytest.raises(ValueError, match="guidance must be >= 0"):
        draw(bind_class(model, 1), guide=free, guidance=-1.0)
    # One weight a sketch: each row is guided by its own w (0 is plain, to rounding).
    mixed = draw(bind_class(model, 1), guide=free, guidance=[0.0, 3.0, 3.0])
    assert np.allclose(mixed[0], plain[0], atol=1e-4)
    assert all(np.allclose(a, b, atol=1e-4) for a, b in zip(mixed[1:], guided[1:], strict=True))
    with pytest.raises(ValueError, match="guidance must be >= 0"):
        draw(bind_class(model, 1), guide=free, guidance=[0.0, -1.0, 1.0])


def test_a_models_own_guidance_per_class() -> None:
    from vinci_cli.errors import ModelFormatError
    from vinci_cli.model.classes import CLASS_GUIDANCE, class_guidance

    model = tiny()
    assert class_guidance(model, [0, 2], 1.0) == [1.0, 1.0]  # none of its own: the default
    model.metadata = {**model.metadata, CLASS_GUIDANCE: {CLASSES[0]: 0.0, CLASSES[2]: 1.5}}
    assert class_guidance(model, [0, 1, 2], 1.0) == [0.0, 1.0, 1.5]
    # a bound class keeps the table and takes its own class's weight for every sketch
    assert class_guidance(bind_class(model, 2), [0, 0], 1.0) == [1.5, 1.5]
    for bad in ({CLASSES[0]: -1.0}, {CLASSES[0]: "x"}, [0.5]):
        model.metadata = {**model.metadata, CLASS_GUIDANCE: bad}
        with pytest.raises(ModelFormatError, match=CLASS_GUIDANCE):
            class_guidance(model, [0], 1.0)


def test_draw_with_guidance(runner, tmp_path) -> None:
    import json

    from vinci_cli.cli import app

    spec = _saved(tmp_path)
    args = ["--class", "dog", "-n", "2", "--seed", "1", "--max-len", "12"]
    runs = (("guided", ["--guidance", "1.5"]), ("default", []), ("plain", ["--guidance", "0"]),
            ("explicit", ["--guidance", str(DEFAULT_GUIDANCE)]))
    for name, extra in runs:
        res = runner.invoke(app, ["draw", "--model", spec, *args, *extra,
                                  "-o", str(tmp_path / f"{name}.json")])
        assert res.exit_code == 0, res.output
    got = {name: json.loads((tmp_path / f"{name}.json").read_text()) for name, _ in runs}
    assert all(r["guidance"] == 1.5 and r["word"] == "dog" for r in got["guided"])
    # Without --guidance a model with classes is guided by DEFAULT_GUIDANCE: the same
    # drawings as asking for it; --guidance 0 is plain sampling.
    assert DEFAULT_GUIDANCE > 0
    assert all(r["guidance"] == DEFAULT_GUIDANCE for r in got["default"])
    assert [r["strokes"] for r in got["default"]] == [r["strokes"] for r in got["explicit"]]
    assert "guidance" not in got["plain"][0]
    res = runner.invoke(app, ["draw", "--model", spec, "--guidance", "-1", "-o",
                              str(tmp_path / "x.json")])
    assert res.exit_code == 2 and "--guidance must be a number >= 0" in res.output
    plain_model = SketchRNN(SketchRNNConfig(enc_rnn_size=8, dec_rnn_size=12, z_size=4,
                                            num_mixture=3, max_seq_len=20))
    plain_model.save(tmp_path / "plain-model")
    res = runner.invoke(app, ["draw", "--model", str(tmp_path / "plain-model"), "--guidance",
                              "1", "-o", str(tmp_path / "x.json")])
    assert res.exit_code == 2 and "class guidance needs a class-conditional model" in res.output
    # ... but without --guidance a model without classes samples plainly, no error.
    res = runner.invoke(app, ["draw", "--model", str(tmp_path / "plain-model"), "-n", "2",
                              "--max-len", "5", "--seed", "0", "-o", str(tmp_path / "p.json")])
    assert res.exit_code == 0, res.output
    assert "guidance" not in json.loads((tmp_path / "p.json").read_text())[0]
    # A model with weights of its own per class: without --guidance each class is drawn
    # at its own weight (the default's elsewhere); --guidance W still sets one for all.
    from vinci_cli.model.classes import CLASS_GUIDANCE

    own = tiny()
    own.metadata = {**own.metadata, CLASS_GUIDANCE: {"dog": 0.25}}
    own.save(tmp_path / "own")
    for name, extra in (("own", []), ("own-set", ["--guidance", "1.5"])):
        res = runner.invoke(app, ["draw", "--model", str(tmp_path / "own"), *args, *extra,
                                  "-o", str(tmp_path / f"{name}.json")])
        assert res.exit_code == 0, res.output
    assert [r["guidance"] for r in json.loads((tmp_path / "own.json").read_text())] == [0.25] * 2
    assert all(r["guidance"] == 1.5 for r in json.loads((tmp_path / "own-set.json").read_text()))
    res = runner.invoke(app, ["draw", "--model", str(tmp_path / "own"), "-n", "4", "--seed",
                              "1", "--max-len", "8", "-o", str(tmp_path / "mixed.json")])
    assert res.exit_code == 0, res.output
    assert {(r["word"] == "dog", r["guidance"])
            for r in json.loads((tmp_path / "mixed.json").read_text())} <= {
        (True, 0.25), (False, DEFAULT_GUIDANCE)}
