"""`vinci score` against an independent numpy implementation of the likelihood definition.

The reference below is written from the issue's definition and the sketch-rnn-js format
facts (../shared/README.md), not from the torch code: it decodes the ``.gen.json`` blobs
itself, runs the BasicLSTMCell one step at a time in float64 and sums the per-target NLLs.
"""

from __future__ import annotations

import base64
import json
import math

import numpy as np
import pytest
import torch
from conftest import SHARED_DATA, SHARED_MODELS, requires_shared
from threadpoolctl import threadpool_limits

from vinci_cli.cli import app
from vinci_cli.sketch.shapes import seed_shape

pytestmark = [requires_shared, pytest.mark.shared]

MODEL_FILES = sorted(SHARED_MODELS.glob("*.gen.json")) if SHARED_MODELS.is_dir() else []


# ----------------------------------------------------------------- the numpy reference


def ref_read(path):
    """(scale_factor, [W_out, b_out, W_x, W_h, b]) straight from the sketch-rnn-js file.

    Weights are held as float32 (as sketch-rnn-js holds them, in Float32Arrays): the score
    of a far-off sketch is chaotic enough that float64 weights shift it by up to 1e-2.
    """
    info, shapes, blobs = json.loads(path.read_text())
    weights = [
        (np.frombuffer(base64.b64decode(b), dtype="<i2").astype(np.float64) * 10.0 / 32767.0)
        .astype(np.float32)
        .astype(np.float64)
        .reshape(s)
        for s, b in zip(shapes, blobs, strict=True)
    ]
    return float(info["scale_factor"]), weights


def _logsumexp(v):
    top = np.max(v)
    return top + np.log(np.sum(np.exp(v - top)))


def _sigmoid(v):
    return 1.0 / (1.0 + np.exp(-v))


def ref_nll(scale, weights, strokes3):
    """Per-step NLL of one stroke-3 pixel sketch, exactly as the definition reads."""
    w_out, b_out, w_x, w_h, b = weights
    hidden = w_h.shape[0]
    m = (w_out.shape[1] - 3) // 6
    s3 = np.asarray(strokes3, dtype=np.float64)
    n = len(s3)
    rows = np.zeros((n + 1, 5))
    rows[:n, 0] = s3[:, 0] / scale
    rows[:n, 1] = s3[:, 1] / scale
    rows[:n, 2] = 1.0 - s3[:, 2]
    rows[:n, 3] = s3[:, 2]
    rows[n] = [0, 0, 0, 0, 1]  # end token: the last target
    inputs = np.vstack([[0, 0, 1, 0, 0], rows[:n]])  # start token, then rows 0..n-1
    h = np.zeros(hidden)
    c = np.zeros(hidden)
    total = 0.0
    for t in range(n + 1):
        gates = inputs[t] @ w_x + h @ w_h + b
        i, j, f, o = np.split(gates, 4)
        c = c * _sigmoid(f + 1.0) + _sigmoid(i) * np.tanh(j)
        h = np.tanh(c) * _sigmoid(o)
        y = h @ w_out + b_out
        pen_logits = y[:3]
        target = rows[t]
        total -= pen_logits[int(np.argmax(target[2:]))] - _logsumexp(pen_logits)
        if t < n:
            pi, mu_x, mu_y, log_sx, log_sy, raw_rho = y[3:].reshape(6, m)
            sx, sy, rho = np.exp(log_sx), np.exp(log_sy), np.tanh(raw_rho)
            zx = (target[0] - mu_x) / sx
            zy = (target[1] - mu_y) / sy
            q = zx**2 + zy**2 - 2 * rho * zx * zy
            log_normal = (
                -q / (2 * (1 - rho**2))
                - math.log(2 * math.pi)
                - np.log(sx)
                - np.log(sy)
                - 0.5 * np.log(1 - rho**2)
            )
            log_pi = pi - _logsumexp(pi)
            # density over pixel offsets: p_pixels(d) = p_units(d / s) / s^2
            total -= float(_logsumexp(log_pi + log_normal)) - 2 * math.log(scale)
    return total / (n + 1)


# ----------------------------------------------------------------- fixtures


@pytest.fixture(scope="module", autouse=True)
def _one_thread():
    # Matrix-vector products: BLAS/torch threads only add contention on a small machine
    # (measured 15× slower with two threads on the shared 2-core CI box).
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    with threadpool_limits(1):
        yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def sketches():
    data = np.load(SHARED_DATA / "aaron_sheep.npz", allow_pickle=True, encoding="latin1")
    test = data["test"]
    lengths = np.array([len(s) for s in test])
    real = [test[i].astype(np.float32) for i in np.argsort(lengths, kind="stable")[:2]]
    seeds = [seed_shape("circle"), seed_shape("zigzag")]
    return real + seeds


@pytest.fixture(scope="module")
def reference(sketches):
    out = np.zeros((len(MODEL_FILES), len(sketches)))
    for i, path in enumerate(MODEL_FILES):
        scale, weights = ref_read(path)
        for j, s in enumerate(sketches):
            out[i, j] = ref_nll(scale, weights, s)
    return out


def test_there_are_24_shared_models():
    assert len(MODEL_FILES) == 24


def test_vinci_score_matches_reference_for_every_shared_model(
    runner, tmp_path, sketches, reference
):
    path = tmp_path / "sketches.json"
    path.write_text(json.dumps([{"strokes": s.tolist()} for s in sketches]))
    args = ["score", str(path), "--json"]
    for f in MODEL_FILES:
        args += ["--model", str(f)]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.stderr
    lines = [json.loads(line) for line in result.stdout.splitlines()]
    assert len(lines) == len(MODEL_FILES) * len(sketches)
    got = np.zeros_like(reference)
    for doc in lines:
        i = [str(f) for f in MODEL_FILES].index(doc["model"])
        j = doc["sketch"]
        assert doc["steps"] == len(sketches[j]) + 1
        got[i, j] = doc["nll"]
    rel = np.abs(got - reference) / np.abs(reference)
    assert rel.max() < 1e-4, f"worst relative error {rel.max():.2e}"


def test_single_sketch_output_shape(runner, tmp_path, sketches, reference):
    path = tmp_path / "one.json"
    path.write_text(json.dumps({"strokes": sketches[2].tolist()}))
    result = runner.invoke(app, ["score", str(path), "--model", str(MODEL_FILES[0]), "--json"])
    assert result.exit_code == 0, result.stderr
    doc = json.loads(result.stdout)
    assert set(doc) == {"model", "nll", "steps"}
    assert doc["steps"] == len(sketches[2]) + 1
    assert doc["nll"] == pytest.approx(reference[0, 2], rel=1e-4)


def test_score_by_store_name(runner, tmp_path, sketches, reference):
    sheep = next(i for i, f in enumerate(MODEL_FILES) if f.name == "sheep.gen.json")
    assert runner.invoke(app, ["models", "import", str(MODEL_FILES[sheep])]).exit_code == 0
    path = tmp_path / "one.json"
    path.write_text(json.dumps({"strokes": sketches[0].tolist()}))
    result = runner.invoke(app, ["score", str(path), "--model", "sheep", "--json"])
    assert result.exit_code == 0, result.stderr
    doc = json.loads(result.stdout)
    assert doc["model"] == "sheep"
    assert doc["nll"] == pytest.approx(reference[sheep, 0], rel=1e-4)
    plain = runner.invoke(app, ["score", str(path), "--model", "sheep"])
    assert plain.exit_code == 0 and "sheep: nll" in plain.stdout


def test_classification_by_lowest_nll_prefers_sheep_for_sheep(reference):
    # The two real sketches are Sheep Market sheep: the sheep model should be among the best.
    sheep = next(i for i, f in enumerate(MODEL_FILES) if f.name == "sheep.gen.json")
    for j in range(2):
        assert np.argsort(reference[:, j]).tolist().index(sheep) < 5


def test_score_bad_inputs(runner, tmp_path):
    missing = runner.invoke(app, ["score", str(tmp_path / "nope.json"), "--model", "x"])
    assert missing.exit_code == 2 and "nope.json" in missing.stderr
    good = tmp_path / "s.json"
    good.write_text(json.dumps({"strokes": [[1, 2, 0], [3, 4, 1]]}))
    no_model = runner.invoke(app, ["score", str(good), "--model", "no-such-model"])
    assert no_model.exit_code == 2
    assert "no-such-model" in no_model.stderr and len(no_model.stderr.strip().splitlines()) == 1
    bad = tmp_path / "bad.json"
    bad.write_text('{"strokes": [[1, 2]]}')
    assert runner.invoke(app, ["score", str(bad), "--model", "x"]).exit_code == 2
