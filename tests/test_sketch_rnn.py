"""The PyTorch Sketch-RNN: cells, encoder, losses, persistence, sampling and scoring."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from vinci_cli.errors import ModelFormatError, ModelNotFoundError
from vinci_cli.model.lstm import LSTMCell, LSTMState
from vinci_cli.model.mixture import offset_log_density
from vinci_cli.model.sampling import sample
from vinci_cli.model.scoring import IncrementalScorer, ScoringBank, sketch_nll
from vinci_cli.model.sketch_rnn import (
    Losses,
    SketchRNN,
    SketchRNNConfig,
    kl_anneal,
    weighted_loss,
)
from vinci_cli.sketch.strokes import normalise, stroke3_to_stroke5

SMALL = {"enc_rnn_size": 12, "dec_rnn_size": 16, "z_size": 6, "num_mixture": 3}


def make_model(seed=0, **kw) -> SketchRNN:
    gen = torch.Generator().manual_seed(seed)
    model = SketchRNN(SketchRNNConfig(**{**SMALL, **kw}), generator=gen)
    with torch.no_grad():  # bigger, varied output weights so that the mixture is not flat
        model.decoder.output.weight.mul_(3.0)
    return model.eval()


def sketches(n=4, seed=0):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        k = int(rng.integers(3, 12))
        s = np.zeros((k, 3), dtype=np.float32)
        s[:, 0:2] = rng.normal(0, 20, (k, 2)).round()
        s[:, 2] = rng.random(k) < 0.25
        s[-1, 2] = 1
        out.append(s)
    return out


def _sig(x):
    return 1 / (1 + np.exp(-x))


# ----------------------------------------------------------------- config


def test_config_defaults_follow_the_paper():
    c = SketchRNNConfig()
    assert (c.enc_rnn_size, c.dec_rnn_size, c.z_size, c.num_mixture) == (256, 512, 128, 20)
    assert c.max_seq_len == 250 and c.conditional and not c.layer_norm
    assert c.output_size == 123


def test_config_rejects_bad_values_and_unknown_keys():
    with pytest.raises(ValueError, match="dec_rnn_size"):
        SketchRNNConfig(dec_rnn_size=0)
    with pytest.raises(ValueError, match="scale_factor"):
        SketchRNNConfig(scale_factor=float("nan"))
    with pytest.raises(ValueError, match="keep_prob"):
        SketchRNNConfig(recurrent_dropout_keep_prob=0.0)
    with pytest.raises(ValueError, match="unknown"):
        SketchRNNConfig.from_dict({"dec_rnn_size": 8, "bogus": 1})
    c = SketchRNNConfig(**SMALL)
    assert SketchRNNConfig.from_dict(c.to_dict()) == c


# ----------------------------------------------------------------- cells


def test_lstm_cell_is_tf_basic_lstm_with_gate_order_ijfo():
    g = torch.Generator().manual_seed(1)
    cell = LSTMCell(5, 4, generator=g)
    with torch.no_grad():
        cell.bias.normal_(generator=g)
    x, h, c = (torch.randn(2, k, generator=g) for k in (5, 4, 4))
    new = cell(x, LSTMState(h, c))
    wx, wh, b = (
        t.detach().numpy().astype(np.float64) for t in (cell.weight_ih, cell.weight_hh, cell.bias)
    )
    z = x.numpy() @ wx + h.numpy() @ wh + b
    i, j, f, o = z[:, :4], z[:, 4:8], z[:, 8:12], z[:, 12:]
    c_ref = c.numpy() * _sig(f + 1.0) + _sig(i) * np.tanh(j)
    h_ref = np.tanh(c_ref) * _sig(o)
    np.testing.assert_allclose(new.c.detach().numpy(), c_ref, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(new.h.detach().numpy(), h_ref, rtol=1e-5, atol=1e-6)


def test_layer_norm_cell_normalises_each_gate_and_the_cell():
    g = torch.Generator().manual_seed(2)
    cell = LSTMCell(3, 4, layer_norm=True, generator=g)
    assert cell.bias is None
    with torch.no_grad():
        cell.ln_gain.uniform_(0.5, 1.5, generator=g)
        cell.ln_bias.normal_(generator=g)
    x, h, c = (torch.randn(1, k, generator=g) for k in (3, 4, 4))
    new = cell(x, LSTMState(h, c))
    z = (x @ cell.weight_ih + h @ cell.weight_hh).detach().numpy()[0].reshape(4, 4)
    z = (z - z.mean(1, keepdims=True)) / np.sqrt(z.var(1, keepdims=True) + 1e-3)
    z = z * cell.ln_gain.detach().numpy().reshape(4, 4) + cell.ln_bias.detach().numpy().reshape(
        4, 4
    )
    i, j, f, o = z
    c_ref = c.numpy()[0] * _sig(f + 1.0) + _sig(i) * np.tanh(j)
    cn = (c_ref - c_ref.mean()) / np.sqrt(c_ref.var() + 1e-3)
    np.testing.assert_allclose(new.c.detach().numpy()[0], c_ref, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(
        new.h.detach().numpy()[0], np.tanh(cn) * _sig(o), rtol=1e-5, atol=1e-6
    )


def test_recurrent_dropout_only_in_training_and_reproducible():
    g = torch.Generator().manual_seed(0)
    cell = LSTMCell(5, 8, keep_prob=0.5, generator=g)
    x, state = torch.randn(3, 5, generator=g), cell.zero_state(3)
    cell.eval()
    assert torch.equal(cell(x, state).h, cell(x, state).h)
    cell.train()
    a = cell(x, state, torch.Generator().manual_seed(3)).h
    b = cell(x, state, torch.Generator().manual_seed(3)).h
    c = cell(x, state, torch.Generator().manual_seed(4)).h
    assert torch.equal(a, b) and not torch.equal(a, c)


# ----------------------------------------------------------------- model


def _batch(sks, scale=1.0):
    t = max(len(s) for s in sks) + 1
    x5 = np.zeros((len(sks), t, 5), dtype=np.float32)
    x5[:, :, 4] = 1
    for b, s in enumerate(sks):
        x5[b, : len(s) + 1] = stroke3_to_stroke5(normalise(s, scale))
    return torch.from_numpy(x5), torch.tensor([len(s) for s in sks])


def test_encoder_ignores_padding():
    model = make_model(layer_norm=True, enc_layer_norm=True)
    sks = sketches(3)
    x5, lengths = _batch(sks)
    enc = model.encode(x5, lengths)
    for b, s in enumerate(sks):
        xb, lb = _batch([s])
        alone = model.encode(xb, lb)
        torch.testing.assert_close(enc.mu[b], alone.mu[0], rtol=1e-5, atol=1e-5)
        torch.testing.assert_close(enc.presig[b], alone.presig[0], rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("layer_norm", [False, True])
def test_encoder_is_two_lstms_over_the_sketch_and_its_reverse(layer_norm):
    model = make_model(3, enc_layer_norm=layer_norm)
    s = sketches(1, seed=4)[0]
    x5, lengths = _batch([s])
    x = x5[0, : len(s)]

    def last_h(cell, rows):
        state = cell.zero_state(1)
        for r in rows:
            state = cell(r[None], state)
        return state.h[0]

    with torch.no_grad():
        h = torch.cat([last_h(model.encoder.fw, x), last_h(model.encoder.bw, x.flip(0))])
        enc = model.encode(x5, lengths)
    torch.testing.assert_close(enc.mu[0], model.encoder.mu(h), rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(enc.presig[0], model.encoder.presig(h), rtol=1e-5, atol=1e-6)


def test_initial_state_and_step_shapes():
    model = make_model()
    z = torch.randn(2, 6, generator=torch.Generator().manual_seed(0))
    state = model.initial_state(z, 2)
    hc = torch.tanh(model.decoder.init(z))
    assert torch.equal(state.h, hc[:, :16]) and torch.equal(state.c, hc[:, 16:])
    x = torch.tensor([[0, 0, 1, 0, 0.0]] * 2)
    with torch.no_grad():
        params, new = model.step(x, state, z)
    assert params.pi_logits.shape == (2, 3) and params.pen_logits.shape == (2, 3)
    assert float(params.rho.abs().max()) < 1 and new.h.shape == (2, 16)
    uncond = make_model(conditional=False)
    assert uncond.encoder is None and uncond.decoder.init is None
    s0 = uncond.initial_state(None, 2)
    assert not s0.h.any() and not s0.c.any()


@torch.no_grad()
def test_losses_are_the_papers_terms_and_train():
    model = make_model(conditional=False, scale_factor=10.0)
    s = sketches(1)[0]
    x5, lengths = _batch([s], scale=10.0)
    losses = model.losses(x5, lengths)
    n = len(s)
    # L_R · N_max equals the score's total NLL minus the pixel Jacobian 2n·ln s.
    total = float(sketch_nll([model], [s])[0, 0]) * (n + 1) - 2 * n * math.log(10.0)
    assert float(losses.recon) * (n + 1) == pytest.approx(total, rel=1e-5)
    assert float(losses.kl) == 0.0
    # Padding rows are end tokens whatever they hold.
    garbage = x5.clone()
    garbage[0, n + 1 :] = 7.0
    longer = torch.cat([x5, torch.full((1, 3, 5), 9.0)], dim=1)
    assert float(model.losses(garbage, lengths).recon) == pytest.approx(float(losses.recon))
    assert float(model.losses(longer, lengths).offset) * (n + 4) == pytest.approx(
        float(losses.offset) * (n + 1), rel=1e-5
    )


def test_vae_losses_backward_and_weighting():
    model = make_model(recurrent_dropout_keep_prob=0.9).train()
    x5, lengths = _batch(sketches(4))
    gen = torch.Generator().manual_seed(0)
    losses = model.losses(x5, lengths, gen)
    assert losses.kl.item() > 0
    assert losses.recon.item() == pytest.approx((losses.offset + losses.pen).item())
    loss = losses.total(kl_weight=0.5, kl_tolerance=0.2, eta=kl_anneal(100))
    loss.backward()
    assert model.encoder.fw.weight_hh.grad is not None
    assert model.decoder.init.weight.grad.abs().sum() > 0
    again = model.losses(x5, lengths, torch.Generator().manual_seed(0))
    assert again.recon.item() == pytest.approx(losses.recon.item())
    low = Losses(torch.tensor(1.0), torch.tensor(0.05), torch.tensor(0.6), torch.tensor(0.4))
    assert float(weighted_loss(low, 0.5, 0.2)) == pytest.approx(1.0 + 0.5 * 0.2)
    assert kl_anneal(0) == pytest.approx(0.01) and kl_anneal(10**7) == pytest.approx(1.0)


def test_offset_density_is_a_normalised_bivariate_mixture():
    y = torch.randn(1, 3 + 6 * 2, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    y[0, 3 + 10 : 3 + 12] = torch.tensor([2.5, -1.0])  # one strongly correlated component
    grid = torch.linspace(-12, 12, 801, dtype=torch.float64)
    gx, gy = torch.meshgrid(grid, grid, indexing="ij")
    dens = torch.exp(
        offset_log_density(y.expand(gx.numel(), -1), gx.reshape(-1), gy.reshape(-1), 2)
    )
    mass = float(dens.sum()) * float(grid[1] - grid[0]) ** 2
    assert mass == pytest.approx(1.0, abs=2e-3)


def test_extreme_correlation_stays_finite():
    y = torch.zeros(1, 9, dtype=torch.float64)
    y[0, 8] = 18.0  # tanh(18) is 1 - 5e-16: naive 1 - ρ² keeps almost no digits
    lp = offset_log_density(
        y, torch.tensor([0.3], dtype=torch.float64), torch.tensor([0.3001], dtype=torch.float64), 1
    )
    # closed form with 1 - ρ² = 1/cosh² and (zx - zy)² dominant
    one_m = 1 / math.cosh(18.0) ** 2
    q = (0.3 - 0.3001) ** 2 + 2 * (1 - math.tanh(18.0)) * 0.3 * 0.3001
    expected = -math.log(2 * math.pi) - 0.5 * math.log(one_m) - 0.5 * q / one_m
    assert float(lp) == pytest.approx(expected, rel=1e-9)


# ----------------------------------------------------------------- persistence


def test_save_load_round_trip(tmp_path):
    model = make_model(layer_norm=True)
    model.metadata["name"] = "tiny"
    model.save(tmp_path / "m")
    back = SketchRNN.load(tmp_path / "m")
    assert back.config == model.config and back.metadata["name"] == "tiny"
    for k, v in model.state_dict().items():
        assert torch.equal(v, back.state_dict()[k]), k
    model.save(tmp_path / "h", float16=True)
    half = SketchRNN.load(tmp_path / "h")
    assert json.loads((tmp_path / "h" / "config.json").read_text())["dtype"] == "float16"
    assert (tmp_path / "h" / "model.safetensors").stat().st_size < (
        tmp_path / "m" / "model.safetensors"
    ).stat().st_size
    assert half.decoder.cell.weight_hh.dtype == torch.float32
    s = sketches(2)
    np.testing.assert_allclose(sketch_nll([half], s), sketch_nll([model], s), rtol=2e-2)


def test_load_rejects_bad_directories(tmp_path):
    with pytest.raises(ModelNotFoundError, match="not a Vinci model directory"):
        SketchRNN.load(tmp_path)
    model = make_model()
    model.save(tmp_path / "m")
    cfg = tmp_path / "m" / "config.json"
    doc = json.loads(cfg.read_text())
    doc["config"]["dec_rnn_size"] = 32
    cfg.write_text(json.dumps(doc))
    with pytest.raises(ModelFormatError, match="shape"):
        SketchRNN.load(tmp_path / "m")
    cfg.write_text('{"format": "vinci-sketch-rnn"')
    with pytest.raises(ModelFormatError, match="config"):
        SketchRNN.load(tmp_path / "m")
    (tmp_path / "m" / "config.json").write_text(json.dumps({**doc, "config": {**SMALL}}))
    (tmp_path / "m" / "model.safetensors").write_bytes(b"garbage")
    with pytest.raises(ModelFormatError, match="weights"):
        SketchRNN.load(tmp_path / "m")


def test_load_rejects_nan_weights(tmp_path):
    from safetensors.torch import load_file, save_file

    model = make_model()
    model.save(tmp_path / "m")
    w = load_file(str(tmp_path / "m" / "model.safetensors"))
    w["decoder.output.bias"][0] = float("nan")
    save_file(w, str(tmp_path / "m" / "model.safetensors"))
    with pytest.raises(ModelFormatError, match="NaN"):
        SketchRNN.load(tmp_path / "m")


# ----------------------------------------------------------------- sampling


def test_sample_is_reproducible_and_batch_of_one_matches_first_of_batch():
    model = make_model(conditional=False, scale_factor=20.0, max_seq_len=40)
    a = sample(model, 5, generator=torch.Generator().manual_seed(7))
    b = sample(model, 5, generator=torch.Generator().manual_seed(7))
    one = sample(model, 1, generator=torch.Generator().manual_seed(7))
    assert len(a) == 5 and all(x.dtype == np.float32 and x.shape[1] == 3 for x in a)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    np.testing.assert_allclose(one[0], a[0], atol=1e-3)
    other = sample(model, 5, generator=torch.Generator().manual_seed(8))
    assert any(len(x) != len(y) or not np.allclose(x, y) for x, y in zip(a, other, strict=True))
    assert all(len(x) <= 40 for x in a)


def test_greedy_batch_equals_greedy_loop_with_per_sketch_seeds():
    model = make_model(conditional=False, scale_factor=15.0)
    seeds = sketches(3, seed=5)
    batch = sample(model, 3, seed_strokes=seeds, greedy=True, max_len=25)
    for s, out in zip(seeds, batch, strict=True):
        alone = sample(model, 1, seed_strokes=s, greedy=True, max_len=25)[0]
        np.testing.assert_allclose(out, alone, atol=1e-3)
        np.testing.assert_array_equal(out[: len(s)], s)  # continuation starts with the seed
        assert len(out) <= len(s) + 25


def test_greedy_follows_the_decoder_modes_step_by_step():
    """The batched sampler against a plain loop over ``model.step`` (greedy: no noise)."""
    model = make_model(conditional=False, scale_factor=5.0)
    seed = sketches(1, seed=9)[0]
    got = sample(model, 1, seed_strokes=seed, greedy=True, max_len=15)[0]
    x = torch.tensor([[0, 0, 1, 0, 0.0]])
    state = model.initial_state(None, 1)
    rows = []
    with torch.no_grad():
        for r in stroke3_to_stroke5(normalise(seed, 5.0), end=False):
            _, state = model.step(x, state)
            x = torch.from_numpy(r)[None]
        for _ in range(15):
            p, state = model.step(x, state)
            k, pen = int(p.pi_logits.argmax()), int(p.pen_logits.argmax())
            if pen == 2:
                break
            rows.append([float(p.mu_x[0, k]) * 5.0, float(p.mu_y[0, k]) * 5.0, float(pen == 1)])
            x = torch.zeros(1, 5)
            x[0, 0], x[0, 1], x[0, 2 + pen] = p.mu_x[0, k], p.mu_y[0, k], 1.0
    expected = np.concatenate([seed, np.array(rows, dtype=np.float32).reshape(-1, 3)])
    np.testing.assert_allclose(got, expected, atol=1e-4)


def test_seed_may_be_a_sketch_record():
    from vinci_cli.sketch.formats import SketchRecord

    model = make_model(conditional=False, scale_factor=15.0)
    seed = sketches(1, seed=2)[0]
    plain = sample(model, 2, seed_strokes=seed, greedy=True, max_len=10)
    record = sample(model, 2, seed_strokes=SketchRecord(seed), greedy=True, max_len=10)
    listed = sample(model, 2, seed_strokes=[SketchRecord(seed)] * 2, greedy=True, max_len=10)
    for a, b, c in zip(plain, record, listed, strict=True):
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(a, c)


def test_conditional_sampling_uses_z():
    model = make_model(max_seq_len=20)
    z = np.ones(6, dtype=np.float32)
    a = sample(model, 2, z=z, greedy=True)
    b = sample(model, 2, z=z, greedy=True)
    # the same call twice, same batch position: bit-equal (the promise)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    # across batch positions a batched matmul may round each row differently (~1e-7)
    assert a[0].shape == a[1].shape
    np.testing.assert_allclose(a[0], a[1], rtol=0, atol=1e-4)
    c = sample(model, 2, z=-z, greedy=True)
    assert len(a[0]) != len(c[0]) or not np.allclose(a[0], c[0])
    with pytest.raises(ValueError, match="z must have shape"):
        sample(model, 2, z=np.ones(5))
    prior = sample(model, 3, generator=torch.Generator().manual_seed(0))
    assert len(prior) == 3


def test_sample_validates_arguments():
    model = make_model(conditional=False)
    with pytest.raises(ValueError, match="n must"):
        sample(model, 0)
    with pytest.raises(ValueError, match="temperature"):
        sample(model, 1, temperature=0)
    with pytest.raises(ValueError, match="max_len"):
        sample(model, 1, max_len=0)
    with pytest.raises(ValueError, match="seed sketches"):
        sample(model, 3, seed_strokes=sketches(2))
    with pytest.raises(ValueError, match="NaN"):
        sample(model, 1, seed_strokes=[[float("nan"), 0, 0]])


def test_temperature_shrinks_the_spread():
    model = make_model(conditional=False, scale_factor=1.0, max_seq_len=30)
    cold = sample(model, 16, temperature=0.05, generator=torch.Generator().manual_seed(1))
    hot = sample(model, 16, temperature=1.0, generator=torch.Generator().manual_seed(1))
    greedy = sample(model, 1, greedy=True)[0]
    assert len(greedy) >= 1
    spread_cold = np.mean([np.std(s[:, :2]) for s in cold if len(s) > 1])
    spread_hot = np.mean([np.std(s[:, :2]) for s in hot if len(s) > 1])
    assert spread_cold < spread_hot


# ----------------------------------------------------------------- scoring


def test_sketch_nll_stacked_equals_one_model_at_a_time():
    models = [
        make_model(0, conditional=False, scale_factor=12.0),
        make_model(1, conditional=False, scale_factor=30.0),
        make_model(2, conditional=False, dec_rnn_size=8),
        make_model(3, layer_norm=True),
        make_model(4),
        make_model(5, conditional=False, scale_factor=3.0),
    ]
    sks = [*sketches(5), np.zeros((0, 3), dtype=np.float32)]
    stacked = sketch_nll(models, sks)
    assert stacked.shape == (6, 6) and np.all(np.isfinite(stacked))
    for i, m in enumerate(models):
        np.testing.assert_allclose(stacked[i], sketch_nll(m, sks)[0], rtol=1e-9)
        for j, s in enumerate(sks):
            assert stacked[i, j] == pytest.approx(float(sketch_nll([m], s)[0, 0]), rel=1e-9)
    fast = ScoringBank(models, dtype=torch.float32, max_stack=2).nll(sks)
    np.testing.assert_allclose(fast, stacked, rtol=1e-4)


def test_conditional_models_are_scored_at_z_zero():
    model = make_model(7)
    s = sketches(1)[0]
    x5, _ = _batch([s])
    z = torch.zeros(1, 6)
    inputs = torch.cat([torch.tensor([[[0, 0, 1, 0, 0.0]]]), x5[:, :-1]], dim=1)
    with torch.no_grad():
        y, _ = model.decode(inputs, z)
    n = len(s)
    off = -offset_log_density(y[0, :n].double(), x5[0, :n, 0].double(), x5[0, :n, 1].double(), 3)
    pen = -torch.log_softmax(y[0].double()[:, :3], -1)[torch.arange(n + 1), x5[0, :, 2:].argmax(-1)]
    expected = (float(off.sum()) + float(pen.sum())) / (n + 1)
    assert float(sketch_nll([model], [s])[0, 0]) == pytest.approx(expected, rel=1e-5)


def test_incremental_scorer_sums_to_sketch_nll():
    models = [make_model(0, conditional=False, scale_factor=8.0), make_model(1)]
    sks = sketches(2, seed=3)
    full = sketch_nll(models, sks)
    scorer = IncrementalScorer(models, batch=2, dtype=torch.float64)
    n = max(len(s) for s in sks)
    total = np.zeros((2, 2))
    for t in range(n):
        rows = np.array([s[t] if t < len(s) else [0, 0, 1] for s in sks], dtype=np.float32)
        step = scorer.score(rows)
        for b, s in enumerate(sks):
            if t < len(s):
                total[:, b] += step[:, b]
            if t == len(s) - 1:
                total[:, b] += scorer.end_nll()[:, b]
    np.testing.assert_allclose(total / np.array([len(s) + 1 for s in sks]), full, rtol=1e-9)
    scorer.reset([1])
    first = IncrementalScorer(models, batch=1, dtype=torch.float64).score(sks[1][0])
    np.testing.assert_allclose(scorer.score(np.stack([sks[0][0], sks[1][0]]))[:, 1], first[:, 0])
    with pytest.raises(ValueError, match="expected 2 rows"):
        scorer.score(sks[0][0])


def test_sketch_nll_accepts_sketch_records_and_checks_values():
    from vinci_cli.sketch.formats import SketchRecord

    model = make_model(conditional=False)
    sks = sketches(2)
    np.testing.assert_array_equal(
        sketch_nll(model, [SketchRecord(s) for s in sks]), sketch_nll(model, sks)
    )
    assert sketch_nll(model, SketchRecord(sks[0])).shape == (1, 1)
    assert sketch_nll(model, sks[0]).shape == (1, 1)
    with pytest.raises(ValueError, match="NaN"):
        sketch_nll(model, [np.array([[np.nan, 0, 1]], np.float32)])
    with pytest.raises(ValueError, match="stroke-3"):
        sketch_nll(model, [np.zeros((3, 2), np.float32)])


def test_tempered_outputs_are_the_density_the_sampler_draws_from():
    """temper(): the sketch-rnn-js temperature as outputs; its density is the sampler's."""
    from vinci_cli.model.mixture import offset_log_density, temper
    from vinci_cli.model.sampling import _sample_rows

    m, tau = 2, 0.5
    g = torch.Generator().manual_seed(3)
    y = torch.randn(1, 3 + 6 * m, generator=g, dtype=torch.float64)
    assert temper(y, m, 1.0) is y
    yt = temper(y, m, tau)
    soft = 0.5 + 0.5 * tau
    pi = torch.softmax(y[0, 3:3 + m] / soft, -1)
    mx, my = y[0, 3 + m:3 + 2 * m], y[0, 3 + 2 * m:3 + 3 * m]
    sx, sy = torch.exp(y[0, 3 + 3 * m:3 + 4 * m]) * tau ** 0.5, torch.exp(
        y[0, 3 + 4 * m:3 + 5 * m]) * tau ** 0.5
    rho = torch.tanh(y[0, 3 + 5 * m:3 + 6 * m])
    dx, dy = torch.tensor([0.3], dtype=torch.float64), torch.tensor([-0.2], dtype=torch.float64)
    zx, zy = (dx - mx) / sx, (dy - my) / sy
    q = (zx ** 2 + zy ** 2 - 2 * rho * zx * zy) / (1 - rho ** 2)
    dens = pi * torch.exp(-q / 2) / (2 * math.pi * sx * sy * torch.sqrt(1 - rho ** 2))
    got = offset_log_density(yt, dx, dy, m)
    assert float(got) == pytest.approx(float(torch.log(dens.sum())), rel=1e-9)
    # the sampler's draws at τ follow it: pen frequencies and the offsets' mean and variance
    n = 20000
    yy = y.float().expand(n, -1)
    offsets, pen = _sample_rows(yy, torch.rand(n, 4, generator=g), m, tau, False)
    want_pen = torch.softmax(y[0, :3] / soft, -1).float()
    freq = torch.bincount(pen, minlength=3).float() / n
    assert torch.allclose(freq, want_pen, atol=0.015)
    mean_x = float((pi * mx).sum())
    var_x = float((pi * (sx ** 2 + mx ** 2)).sum()) - mean_x ** 2
    assert float(offsets[:, 0].mean()) == pytest.approx(mean_x, abs=0.03 * var_x ** 0.5 + 0.01)
    assert float(offsets[:, 0].var()) == pytest.approx(var_x, rel=0.05)
