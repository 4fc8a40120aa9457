"""Import and export of Magenta's sketch-rnn-js ``.gen.json`` decoders.

The file is a JSON list ``[info, shapes, blobs]``:

- ``info``: ``name``, ``scale_factor`` (pixels per model unit), ``max_seq_len``, ``mode``,
  ``version`` and sometimes training figures (``r_loss``, ``kl_loss``, ``training_size``);
- ``shapes`` = ``[[H, 123], [123], [5, 4H], [H, 4H], [4H]]``: output kernel, output bias,
  LSTM input kernel, LSTM recurrent kernel, LSTM bias (``123 = 3 + 6M``);
- ``blobs``: one base64 string per shape, little-endian int16; weight = 10 · raw / 32767.

The LSTM is TensorFlow's BasicLSTMCell (gates i, j, f, o, forget bias +1.0) reading the
previous stroke-5 row only (an unconditional decoder). A ``.vae`` file (17 blobs: encoder
too) is told apart by its blob count and refused: only decoders are supported.
"""

from __future__ import annotations

import base64
import binascii
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import torch

from vinci_cli import limits
from vinci_cli.errors import ModelFormatError, ModelNotFoundError
from vinci_cli.fileio import write_text
from vinci_cli.model.sketch_rnn import SketchRNN, SketchRNNConfig

WEIGHT_RANGE = 10.0
"""Weights are stored as int16 fractions of ±10."""
INT16_MAX = 32767
GEN_BLOBS = 5
VAE_BLOBS = 17


def _fail(path: str | Path, what: str) -> ModelFormatError:
    return ModelFormatError(f"{path}: {what}")


def _decode_blob(path: str | Path, i: int, blob: Any, shape: tuple[int, ...]) -> np.ndarray:
    if not isinstance(blob, str):
        raise _fail(path, f"blob {i} is not a base64 string")
    try:
        raw = base64.b64decode(blob, validate=True)
    except (binascii.Error, ValueError):
        raise _fail(path, f"blob {i} is not valid base64 (truncated?)") from None
    expected = int(np.prod(shape))
    if len(raw) != 2 * expected:
        raise _fail(
            path,
            f"blob {i} holds {len(raw) // 2} values, shape {list(shape)} needs {expected} "
            "(truncated or wrong shape)",
        )
    # Correctly rounded float32 of 10·raw/32767 (computed in float64, then rounded once).
    values = np.frombuffer(raw, dtype="<i2").astype(np.float64) * (WEIGHT_RANGE / INT16_MAX)
    return values.astype(np.float32).reshape(shape)


def _shape(path: str | Path, i: int, item: Any) -> tuple[int, ...]:
    if (
        not isinstance(item, list)
        or not item
        or not all(isinstance(d, int) and not isinstance(d, bool) and d > 0 for d in item)
    ):
        raise _fail(path, f"shape {i} is not a list of positive integers: {item!r}")
    return tuple(item)


def parse_gen_json(text: str, path: str | Path = "<model>") -> SketchRNN:
    """Build an unconditional :class:`SketchRNN` from the text of a ``.gen.json`` file."""
    try:
        doc = limits.load_json(text, str(path), ModelFormatError)
    except json.JSONDecodeError as exc:
        raise _fail(path, f"not valid JSON (truncated?): {exc.msg} at char {exc.pos}") from None
    if not isinstance(doc, list) or len(doc) != 3:
        raise _fail(path, "expected a JSON list [info, shapes, blobs]")
    info, shapes, blobs = doc
    if not isinstance(info, dict) or not isinstance(shapes, list) or not isinstance(blobs, list):
        raise _fail(path, "expected [info (object), shapes (list), blobs (list)]")
    if len(blobs) == VAE_BLOBS:
        raise _fail(
            path,
            "is a sketch-rnn-js .vae model (17 blobs); only .gen decoders "
            "(5 blobs) can be imported",
        )
    if len(blobs) != GEN_BLOBS:
        raise _fail(path, f"has {len(blobs)} weight blobs; a .gen decoder has {GEN_BLOBS}")
    if len(shapes) != GEN_BLOBS:
        raise _fail(path, f"has {len(shapes)} shapes for {len(blobs)} blobs")
    dims = [_shape(path, i, s) for i, s in enumerate(shapes)]

    hidden = dims[0][0] if len(dims[0]) == 2 else -1
    out = dims[0][1] if len(dims[0]) == 2 else -1
    want = [(hidden, out), (out,), (5, 4 * hidden), (hidden, 4 * hidden), (4 * hidden,)]
    if hidden < 1 or dims != want:
        raise _fail(
            path,
            f"shapes {[list(d) for d in dims]} do not form a decoder "
            "[[H,3+6M],[3+6M],[5,4H],[H,4H],[4H]]",
        )
    if (out - 3) % 6 or out <= 3:
        raise _fail(path, f"output size {out} is not 3 + 6·M")
    num_mixture = (out - 3) // 6

    scale = info.get("scale_factor")
    if isinstance(scale, bool) or not isinstance(scale, int | float):
        raise _fail(path, f"info.scale_factor is missing or not a number: {scale!r}")
    if not (math.isfinite(scale) and scale > 0):
        raise _fail(path, f"info.scale_factor must be a positive finite number, got {scale!r}")
    max_len = info.get("max_seq_len", 250)
    if (
        isinstance(max_len, bool)
        or not isinstance(max_len, int | float)
        or not (math.isfinite(max_len) and max_len >= 1)
    ):
        raise _fail(path, f"info.max_seq_len must be a positive number, got {max_len!r}")

    w_out, b_out, w_ih, w_hh, bias = (
        _decode_blob(path, i, b, d) for i, (b, d) in enumerate(zip(blobs, dims, strict=True))
    )
    config = SketchRNNConfig(
        dec_rnn_size=hidden,
        num_mixture=num_mixture,
        max_seq_len=int(max_len),
        conditional=False,
        layer_norm=False,
        forget_bias=1.0,
        scale_factor=float(scale),
    )
    meta = {
        "name": str(info.get("name", Path(str(path)).name.split(".")[0])),
        "source": "sketch-rnn-js",
        "info": {k: v for k, v in info.items() if isinstance(v, str | int | float | bool)},
    }
    model = SketchRNN(config, metadata=meta, init_weights=False)
    with torch.no_grad():
        model.decoder.cell.weight_ih.copy_(torch.from_numpy(w_ih))
        model.decoder.cell.weight_hh.copy_(torch.from_numpy(w_hh))
        model.decoder.cell.bias.copy_(torch.from_numpy(bias))
        model.decoder.output.weight.copy_(torch.from_numpy(w_out.T.copy()))
        model.decoder.output.bias.copy_(torch.from_numpy(b_out))
    model.eval()
    return model


def read_gen_json(path: str | Path) -> SketchRNN:
    """Read a sketch-rnn-js ``.gen.json`` file; ModelNotFoundError / ModelFormatError."""
    p = Path(path)
    if not p.is_file():
        raise ModelNotFoundError(f"{p}: no such model file")
    try:
        text = limits.read_bytes(p, str(p), ModelFormatError).decode("utf-8")
    except UnicodeDecodeError:
        raise _fail(p, "is not UTF-8 JSON text") from None
    except OSError as exc:
        raise _fail(p, f"cannot be read ({exc.strerror or exc})") from None
    return parse_gen_json(text, p)


def _encode_blob(name: str, w: np.ndarray) -> str:
    w = np.asarray(w, dtype=np.float64)
    if not np.all(np.isfinite(w)):
        raise ModelFormatError(f"cannot export: {name} holds NaN or infinite weights")
    peak = float(np.abs(w).max()) if w.size else 0.0
    if peak > WEIGHT_RANGE:
        raise ModelFormatError(
            f"cannot export: {name} has a weight of magnitude {peak:.3g}, beyond the "
            f"±{WEIGHT_RANGE:g} that the sketch-rnn-js int16 format can hold"
        )
    raw = np.clip(np.rint(w * (INT16_MAX / WEIGHT_RANGE)), -INT16_MAX, INT16_MAX)
    return base64.b64encode(raw.astype("<i2").tobytes()).decode("ascii")


def to_gen_json(model: SketchRNN, name: str | None = None) -> str:
    """Serialise an unconditional plain-LSTM Vinci decoder as sketch-rnn-js ``.gen.json`` text."""
    cfg = model.config
    if cfg.conditional:
        raise ModelFormatError(
            "cannot export: sketch-rnn-js .gen files hold unconditional decoders; this model "
            "is a conditional VAE"
        )
    if cfg.layer_norm:
        raise ModelFormatError(
            "cannot export: sketch-rnn-js .gen files use a plain LSTM, not the layer-norm cell"
        )
    if cfg.forget_bias != 1.0:
        raise ModelFormatError(
            f"cannot export: sketch-rnn-js adds forget bias 1.0, this model uses {cfg.forget_bias}"
        )
    cell, out = model.decoder.cell, model.decoder.output
    arrays = [
        ("output kernel", out.weight.detach().cpu().numpy().T),
        ("output bias", out.bias.detach().cpu().numpy()),
        ("LSTM input kernel", cell.weight_ih.detach().cpu().numpy()),
        ("LSTM recurrent kernel", cell.weight_hh.detach().cpu().numpy()),
        ("LSTM bias", cell.bias.detach().cpu().numpy()),
    ]
    blobs = [_encode_blob(n, a) for n, a in arrays]
    info = {
        "mode": 2,
        "version": 6,
        "max_seq_len": cfg.max_seq_len,
        "name": name or str(model.metadata.get("name", "vinci")),
        "scale_factor": cfg.scale_factor,
    }
    shapes = [list(a.shape) for _, a in arrays]
    return json.dumps([info, shapes, blobs], separators=(",", ":"), allow_nan=False)


def write_gen_json(model: SketchRNN, path: str | Path, name: str | None = None) -> Path:
    """Export ``model`` to ``path`` atomically (nothing is written if it cannot be exported)."""
    text = to_gen_json(model, name)
    return write_text(path, text)
