"""sketch-rnn-js ``.gen.json`` import and export."""

from __future__ import annotations

import base64
import json

import numpy as np
import pytest
import torch
from conftest import SHARED_MODELS

from vinci_cli.errors import ModelFormatError, ModelNotFoundError
from vinci_cli.model.scoring import sketch_nll
from vinci_cli.model.sketch_rnn import SketchRNN, SketchRNNConfig
from vinci_cli.model.sketch_rnn_js import parse_gen_json, read_gen_json, to_gen_json, write_gen_json

SHEEP = SHARED_MODELS / "sheep.gen.json"


def tiny_gen(hidden=4, mixtures=2, scale=12.5, seed=0) -> list:
    """A valid little .gen.json document with random int16 weights."""
    rng = np.random.default_rng(seed)
    out = 3 + 6 * mixtures
    shapes = [[hidden, out], [out], [5, 4 * hidden], [hidden, 4 * hidden], [4 * hidden]]
    blobs = [
        base64.b64encode(
            rng.integers(-6000, 6000, int(np.prod(s))).astype("<i2").tobytes()
        ).decode()
        for s in shapes
    ]
    info = {"name": "tiny", "scale_factor": scale, "max_seq_len": 60, "mode": 2, "version": 6}
    return [info, shapes, blobs]


def sketches():
    rng = np.random.default_rng(1)
    out = []
    for k in (5, 9, 14):
        s = np.zeros((k, 3), dtype=np.float32)
        s[:, :2] = rng.normal(0, 25, (k, 2)).round()
        s[::4, 2] = 1
        s[-1, 2] = 1
        out.append(s)
    return out


def test_parse_builds_an_unconditional_decoder_with_the_blob_values():
    doc = tiny_gen()
    model = parse_gen_json(json.dumps(doc))
    cfg = model.config
    assert not cfg.conditional and model.encoder is None
    assert (cfg.dec_rnn_size, cfg.num_mixture, cfg.scale_factor, cfg.max_seq_len) == (
        4,
        2,
        12.5,
        60,
    )
    raw = np.frombuffer(base64.b64decode(doc[2][3]), dtype="<i2").reshape(4, 16)
    np.testing.assert_allclose(
        model.decoder.cell.weight_hh.detach().numpy(), 10.0 * raw / 32767, rtol=1e-6
    )
    raw_out = np.frombuffer(base64.b64decode(doc[2][0]), dtype="<i2").reshape(4, 15)
    np.testing.assert_allclose(
        model.decoder.output.weight.detach().numpy(), (10.0 * raw_out / 32767).T, rtol=1e-6
    )
    assert model.metadata["name"] == "tiny" and model.metadata["source"] == "sketch-rnn-js"


def test_export_of_an_import_is_blob_identical():
    doc = tiny_gen(seed=3)
    again = json.loads(to_gen_json(parse_gen_json(json.dumps(doc))))
    assert again[1] == doc[1] and again[2] == doc[2]
    assert again[0]["scale_factor"] == 12.5 and again[0]["name"] == "tiny"


@pytest.mark.shared
def test_shared_sheep_imports_and_round_trips(shared_models, tmp_path):
    model = read_gen_json(shared_models / "sheep.gen.json")
    assert model.config.dec_rnn_size == 512 and model.config.num_mixture == 20
    assert model.config.scale_factor == pytest.approx(63.0983)
    out = write_gen_json(model, tmp_path / "sheep.gen.json")
    original = json.loads((shared_models / "sheep.gen.json").read_text())
    exported = json.loads(out.read_text())
    assert exported[1] == original[1] and exported[2] == original[2]


def test_vinci_decoder_round_trip_scores_alike_within_quantisation(tmp_path):
    gen = torch.Generator().manual_seed(0)
    model = SketchRNN(
        SketchRNNConfig(dec_rnn_size=24, num_mixture=4, conditional=False, scale_factor=9.0),
        generator=gen,
    ).eval()
    path = write_gen_json(model, tmp_path / "mine.gen.json", name="mine")
    back = read_gen_json(path)
    # Quantisation step 10/32767 ≈ 3e-4: every weight moves by at most half of it.
    for key, value in model.state_dict().items():
        assert (back.state_dict()[key] - value).abs().max() <= 10 / 32767 / 2 + 1e-7, key
    a, b = sketch_nll([model], sketches()), sketch_nll([back], sketches())
    np.testing.assert_allclose(a, b, rtol=2e-3)
    assert json.loads(path.read_text())[0]["name"] == "mine"


def test_export_refuses_what_the_format_cannot_hold(tmp_path):
    cases = [
        (SketchRNNConfig(enc_rnn_size=4, dec_rnn_size=8, z_size=2, num_mixture=2), "conditional"),
        (
            SketchRNNConfig(dec_rnn_size=8, num_mixture=2, conditional=False, layer_norm=True),
            "layer-norm",
        ),
        (
            SketchRNNConfig(dec_rnn_size=8, num_mixture=2, conditional=False, forget_bias=0.0),
            "forget bias",
        ),
    ]
    for cfg, match in cases:
        with pytest.raises(ModelFormatError, match=match):
            write_gen_json(SketchRNN(cfg), tmp_path / "x.gen.json")
    big = SketchRNN(SketchRNNConfig(dec_rnn_size=8, num_mixture=2, conditional=False))
    with torch.no_grad():
        big.decoder.cell.weight_hh[0, 0] = 12.0
    with pytest.raises(ModelFormatError, match="±10"):
        write_gen_json(big, tmp_path / "x.gen.json")
    with torch.no_grad():
        big.decoder.cell.weight_hh[0, 0] = float("nan")
    with pytest.raises(ModelFormatError, match="NaN"):
        write_gen_json(big, tmp_path / "x.gen.json")
    assert not list(tmp_path.iterdir())  # nothing half-written


def _mutations():
    def truncated(doc):
        return json.dumps(doc)[:-200]

    def blob_cut(doc):
        doc[2][3] = doc[2][3][:-8]
        return json.dumps(doc)

    def bad_base64(doc):
        doc[2][1] = "!!!not base64!!!"
        return json.dumps(doc)

    def wrong_shape(doc):
        doc[1][2] = [6, 16]
        return json.dumps(doc)

    def four_blobs(doc):
        doc[2] = doc[2][:4]
        doc[1] = doc[1][:4]
        return json.dumps(doc)

    def vae(doc):
        doc[2] = doc[2] * 3 + doc[2][:2]
        return json.dumps(doc)

    def nan_scale(doc):
        doc[0]["scale_factor"] = float("nan")
        return json.dumps(doc)

    def not_a_list(doc):
        return json.dumps({"info": doc[0]})

    def bad_mixture(doc):
        doc[1][0] = [4, 14]
        doc[1][1] = [14]
        return json.dumps(doc)

    return {
        "truncated": (truncated, "not valid JSON"),
        "blob_cut": (blob_cut, "blob 3"),
        "bad_base64": (bad_base64, "base64"),
        "wrong_shape": (wrong_shape, "shapes"),
        "four_blobs": (four_blobs, "4 weight blobs"),
        "vae": (vae, ".vae"),
        "nan_scale": (nan_scale, "scale_factor"),
        "not_a_list": (not_a_list, "JSON list"),
        "bad_mixture": (bad_mixture, "3 \\+ 6"),
    }


@pytest.mark.parametrize("case", sorted(_mutations()))
def test_bad_files_give_one_line_errors(case, tmp_path):
    mutate, match = _mutations()[case]
    path = tmp_path / "bad.gen.json"
    path.write_text(mutate(tiny_gen()))
    with pytest.raises(ModelFormatError, match=match) as err:
        read_gen_json(path)
    assert "\n" not in str(err.value) and str(path) in str(err.value)


def test_missing_file():
    with pytest.raises(ModelNotFoundError, match="no such model file"):
        read_gen_json("/nonexistent/x.gen.json")
