"""Sketch-RNN (Ha & Eck 2017, "A Neural Representation of Sketch Drawings") in PyTorch.

The model is a VAE: a bidirectional LSTM encoder reads a normalised stroke-5 sketch and
gives ``mu`` and ``presig`` (eq. 2: ``sigma = exp(presig / 2)``, ``z = mu + sigma * eps``);
the decoder LSTM starts from ``h0, c0 = tanh(W z + b)`` and reads the previous stroke-5
row concatenated with ``z`` (unconditional models: zero state, no ``z``); its output is a
mixture density network (MDN) of ``num_mixture`` bivariate normals for the offset plus
three pen logits (eqs. 3–6).

The LSTM cells are written here (not ``torch.nn.LSTM``) so that the gate order (i, j, f, o),
the forget bias (+1.0, as TensorFlow's ``BasicLSTMCell`` and sketch-rnn-js) and the state
order are explicit; sketch-rnn-js weights load exactly. Units: every tensor here is in
*normalised* model units (pixels / ``scale_factor``); the sampling and scoring functions
convert from and to pixels at their boundary.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch
from torch import Tensor, nn

from vinci_cli.errors import ModelFormatError, ModelNotFoundError
from vinci_cli.fileio import write_bytes, write_json
from vinci_cli.model.lstm import (
    LNParams,
    LSTMCell,
    LSTMState,
    dropout,
    fresh_generator,
    lstm_update,
)
from vinci_cli.sketch.strokes import as_stroke3, check_finite, normalise, stroke3_to_stroke5

FORMAT_NAME = "vinci-sketch-rnn"
FORMAT_VERSION = 1
WEIGHTS_FILE = "model.safetensors"
CONFIG_FILE = "config.json"


# --------------------------------------------------------------------------- config


@dataclass(frozen=True)
class SketchRNNConfig:
    """Sketch-RNN hyperparameters; defaults follow Ha & Eck (2017) and magenta's HParams."""

    enc_rnn_size: int = 256
    """Units of each direction of the bidirectional LSTM encoder."""
    dec_rnn_size: int = 512
    """Units of the decoder LSTM."""
    z_size: int = 128
    """Size of the latent vector z."""
    num_mixture: int = 20
    """Number of bivariate normals in the offset mixture (M)."""
    max_seq_len: int = 250
    """Longest sketch (stroke-5 rows) the model is trained on; the default sampling length."""
    conditional: bool = True
    """Encoder + z-conditioned decoder (a VAE); False = decoder-only (unconditional)."""
    layer_norm: bool = False
    """Use the layer-normalised LSTM cell in the decoder."""
    enc_layer_norm: bool = False
    """Use the layer-normalised LSTM cell in the encoder."""
    recurrent_dropout_keep_prob: float = 0.9
    """Keep probability of recurrent dropout on the cell candidate (Semeniuta et al. 2016);
    1.0 turns it off. Active only in training mode."""
    input_dropout_keep_prob: float = 1.0
    """Keep probability of dropout on the decoder input (1.0 = off)."""
    output_dropout_keep_prob: float = 1.0
    """Keep probability of dropout on the decoder output h (1.0 = off)."""
    forget_bias: float = 1.0
    """Constant added to the forget-gate pre-activation (TensorFlow BasicLSTMCell: 1.0)."""
    scale_factor: float = 1.0
    """Pixels per model unit: sketches are divided by it on the way in."""

    def __post_init__(self) -> None:
        for name in ("enc_rnn_size", "dec_rnn_size", "z_size", "num_mixture", "max_seq_len"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        for name in (
            "recurrent_dropout_keep_prob",
            "input_dropout_keep_prob",
            "output_dropout_keep_prob",
        ):
            value = getattr(self, name)
            if not 0.0 < value <= 1.0:
                raise ValueError(f"{name} must be in (0, 1], got {value!r}")
        if not (math.isfinite(self.scale_factor) and self.scale_factor > 0):
            raise ValueError(f"scale_factor must be a positive number, got {self.scale_factor!r}")

    @property
    def output_size(self) -> int:
        """Width of the MDN output: 3 pen logits + 6 values per mixture component."""
        return 3 + 6 * self.num_mixture

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SketchRNNConfig:
        """Build from a dict; unknown keys are an error (ValueError)."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown Sketch-RNN config keys: {', '.join(unknown)}")
        return cls(**data)


# --------------------------------------------------------------------------- records


class EncoderOutput(NamedTuple):
    """Posterior parameters: z ~ N(mu, exp(presig)), eq. 2 (presig = log sigma^2)."""

    mu: Tensor
    presig: Tensor


class MixtureParams(NamedTuple):
    """One decoder step's output distribution (eqs. 3–6); all shapes (B, M) except pen."""

    pen_logits: Tensor
    """(B, 3) logits of (p1, p2, p3)."""
    pi_logits: Tensor
    mu_x: Tensor
    mu_y: Tensor
    log_sigma_x: Tensor
    log_sigma_y: Tensor
    rho: Tensor
    """Correlation, already tanh'd into (-1, 1)."""


class ForwardOutput(NamedTuple):
    """Teacher-forced pass: raw MDN outputs for each target row and the latent used."""

    output: Tensor
    """(B, T, 3 + 6M) raw decoder outputs (split with :func:`split_output`)."""
    mu: Tensor | None
    presig: Tensor | None
    z: Tensor | None


class Losses(NamedTuple):
    """The raw terms of the Sketch-RNN loss (scalars, averaged over the batch)."""

    recon: Tensor
    """L_R = L_s + L_p (eq. 9–10)."""
    kl: Tensor
    """L_KL (eq. 11); zero for unconditional models."""
    offset: Tensor
    """L_s: offset NLL summed over the non-end targets, divided by N_max (eq. 9)."""
    pen: Tensor
    """L_p: pen cross-entropy summed over all N_max targets, divided by N_max (eq. 10)."""

    def total(self, kl_weight: float, kl_tolerance: float, eta: float = 1.0) -> Tensor:
        """Weighted loss L_R + w_KL · η · max(L_KL, KL_min), §3.3 eq. 12 (η anneals w_KL)."""
        return weighted_loss(self, kl_weight=kl_weight, kl_tolerance=kl_tolerance, eta=eta)


def weighted_loss(
    losses: Losses, kl_weight: float, kl_tolerance: float, eta: float = 1.0
) -> Tensor:
    """``L_R + kl_weight · eta · max(L_KL, kl_tolerance)`` (Ha & Eck eq. 12 with KL_min).

    ``eta`` is the annealing factor ``η_step = 1 − (1 − η_min)·R^step`` of §3.3, which the
    trainer computes (see :func:`kl_anneal`).
    """
    kl = torch.clamp(losses.kl, min=kl_tolerance)
    return losses.recon + kl_weight * eta * kl


def kl_anneal(step: int, eta_min: float = 0.01, decay: float = 0.99995) -> float:
    """η_step = 1 − (1 − η_min)·R^step (Ha & Eck §3.3; magenta kl_weight_start / kl_decay_rate)."""
    return 1.0 - (1.0 - eta_min) * decay**step


# --------------------------------------------------------------------------- encoder


def _reverse_padded(x: Tensor, lengths: Tensor) -> Tensor:
    """Reverse each sequence of ``x (B, T, D)`` within its own length (padding stays put)."""
    steps = x.shape[1]
    t = torch.arange(steps, device=x.device)[None, :]
    idx = torch.where(t < lengths[:, None], lengths[:, None] - 1 - t, t)
    return x.gather(1, idx[:, :, None].expand(-1, -1, x.shape[2]))


class Encoder(nn.Module):
    """Bidirectional LSTM over the sketch; the final h of both directions → (mu, presig)."""

    def __init__(self, config: SketchRNNConfig, init: bool = True) -> None:
        super().__init__()
        keep = config.recurrent_dropout_keep_prob
        size = config.enc_rnn_size
        kw = {"forget_bias": config.forget_bias, "layer_norm": config.enc_layer_norm, "init": init}
        self.fw = LSTMCell(5, size, keep_prob=keep, **kw)
        self.bw = LSTMCell(5, size, keep_prob=keep, **kw)
        self.mu = nn.Linear(2 * size, config.z_size)
        self.presig = nn.Linear(2 * size, config.z_size)

    def forward(
        self, x5: Tensor, lengths: Tensor, generator: torch.Generator | None = None
    ) -> EncoderOutput:
        """Both directions run as one stacked LSTM (a batched matmul per step).

        The backward direction reads each sketch reversed within its own length; past a
        sketch's length its state is frozen, so padding never reaches the final h.
        """
        lengths = lengths.to(device=x5.device, dtype=torch.long)
        if lengths.min() < 1:
            raise ValueError("every sketch to encode needs at least one row")
        fw, bw = self.fw, self.bw
        xs = torch.stack([x5, _reverse_padded(x5, lengths)])  # (2, B, T, 5)
        xw = xs @ torch.stack([fw.weight_ih, bw.weight_ih])[:, None]  # (2, B, T, 4H)
        if fw.bias is not None and bw.bias is not None:
            xw = xw + torch.stack([fw.bias, bw.bias])[:, None, None]
        w_hh = torch.stack([fw.weight_hh, bw.weight_hh])  # (2, H, 4H)
        ln = None
        p_fw, p_bw = fw.ln_params(), bw.ln_params()
        if p_fw is not None and p_bw is not None:
            ln = LNParams(*(torch.stack([a, b])[:, None] for a, b in zip(p_fw, p_bw, strict=True)))
        keep = fw.keep_prob if self.training else 1.0
        batch, hidden = x5.shape[0], fw.hidden_size
        h = x5.new_zeros(2, batch, hidden)
        c = x5.new_zeros(2, batch, hidden)
        # unbind, not xw[:, :, t]: each slice's backward would allocate a full-size gradient.
        for t, xw_t in enumerate(xw.unbind(2)[: int(lengths.max())]):
            new = lstm_update(xw_t + torch.bmm(h, w_hh), c, fw.forget_bias, ln, keep, generator)
            live = (t < lengths)[None, :, None]
            h = torch.where(live, new.h, h)
            c = torch.where(live, new.c, c)
        h_fw, h_bw = h.unbind(0)
        h = torch.cat([h_fw, h_bw], dim=-1)
        return EncoderOutput(self.mu(h), self.presig(h))


# --------------------------------------------------------------------------- decoder


def split_output(y: Tensor, num_mixture: int) -> MixtureParams:
    """Split raw MDN outputs ``(…, 3 + 6M)``: 3 pen logits, then M each of π, μx, μy,
    log σx, log σy, raw ρ (the sketch-rnn and sketch-rnn-js layout)."""
    m = num_mixture
    pen = y[..., :3]
    pi, mx, my, lsx, lsy, r = y[..., 3 : 3 + 6 * m].split(m, dim=-1)
    return MixtureParams(pen, pi, mx, my, lsx, lsy, torch.tanh(r))


class Decoder(nn.Module):
    """The decoder LSTM (plain or layer-norm) with the MDN output layer.

    ``init`` maps z to the initial state (conditional models only): the first H outputs
    are h0, the next H are c0, both through tanh.
    """

    def __init__(self, config: SketchRNNConfig, init: bool = True) -> None:
        super().__init__()
        size = config.dec_rnn_size
        in_size = 5 + (config.z_size if config.conditional else 0)
        self.cell = LSTMCell(
            in_size,
            size,
            forget_bias=config.forget_bias,
            layer_norm=config.layer_norm,
            keep_prob=config.recurrent_dropout_keep_prob,
            init=init,
        )
        self.init = nn.Linear(config.z_size, 2 * size) if config.conditional else None
        self.output = nn.Linear(size, config.output_size)


# --------------------------------------------------------------------------- model


class SketchRNN(nn.Module):
    """Sketch-RNN VAE (or decoder-only model when ``config.conditional`` is False)."""

    def __init__(
        self,
        config: SketchRNNConfig | None = None,
        metadata: dict | None = None,
        *,
        init_weights: bool = True,
        generator: torch.Generator | None = None,
    ) -> None:
        """Weights are initialised from ``generator`` (CPU; None: fresh entropy), or left
        uninitialised with ``init_weights=False`` (when they are about to be loaded)."""
        super().__init__()
        self.config = config or SketchRNNConfig()
        self.metadata: dict[str, Any] = dict(metadata or {})
        """Free-form provenance (name, source, training notes); saved in config.json."""
        self.encoder = Encoder(self.config, init=False) if self.config.conditional else None
        self.decoder = Decoder(self.config, init=False)
        if init_weights:
            self.reset_parameters(generator)

    def reset_parameters(self, generator: torch.Generator | None = None) -> None:
        """Initialise every weight from ``generator``: LSTM cells as :class:`LSTMCell`,
        linear layers uniform in ±1/√fan_in (torch's default), all reproducibly."""
        generator = generator or fresh_generator()
        with torch.no_grad():
            for module in self.modules():
                if isinstance(module, LSTMCell):
                    module.reset_parameters(generator)
                elif isinstance(module, nn.Linear):
                    bound = 1.0 / math.sqrt(module.in_features)
                    nn.init.uniform_(module.weight, -bound, bound, generator=generator)
                    nn.init.uniform_(module.bias, -bound, bound, generator=generator)

    # -- pieces ---------------------------------------------------------------------

    @property
    def device(self) -> torch.device:
        return self.decoder.output.weight.device

    def encode(
        self, x5: Tensor, lengths: Tensor, generator: torch.Generator | None = None
    ) -> EncoderOutput:
        """Posterior of normalised stroke-5 batches ``x5 (B, T, 5)`` with ``lengths`` rows."""
        if self.encoder is None:
            raise ValueError("this Sketch-RNN is unconditional (decoder only); it has no encoder")
        return self.encoder(x5, lengths, generator)

    @staticmethod
    def reparameterize(enc: EncoderOutput, generator: torch.Generator | None = None) -> Tensor:
        """z = mu + exp(presig / 2) · ε, ε ~ N(0, I) (eq. 2)."""
        eps = torch.randn(
            enc.mu.shape, generator=generator, device=enc.mu.device, dtype=enc.mu.dtype
        )
        return enc.mu + torch.exp(enc.presig / 2) * eps

    def initial_state(self, z: Tensor | None, batch: int) -> LSTMState:
        """h0, c0 = tanh(W z + b) split as (h, c) (conditional); zeros when unconditional."""
        if self.decoder.init is None:
            return self.decoder.cell.zero_state(batch, self.device)
        if z is None:
            raise ValueError("a conditional Sketch-RNN needs z for its initial state")
        hc = torch.tanh(self.decoder.init(z))
        h, c = hc.split(self.config.dec_rnn_size, dim=-1)
        return LSTMState(h, c)

    def _z_projection(self, z: Tensor | None) -> Tensor | None:
        """The constant z part of the decoder input projection, ``z · W_ih[5:]``."""
        if not self.config.conditional:
            return None
        if z is None:
            raise ValueError("a conditional Sketch-RNN needs z as decoder input")
        return z @ self.decoder.cell.weight_ih[5:]

    def _x_projection(self, x5: Tensor, zw: Tensor | None) -> Tensor:
        cell = self.decoder.cell
        xw = x5 @ cell.weight_ih[:5]
        if zw is not None:
            xw = xw + (zw if xw.dim() == zw.dim() else zw.unsqueeze(-2))
        return xw + cell.bias if cell.bias is not None else xw

    def step_raw(
        self,
        x5: Tensor,
        state: LSTMState,
        z: Tensor | None = None,
        generator: torch.Generator | None = None,
    ) -> tuple[Tensor, LSTMState]:
        """One decoder step; raw MDN output ``(B, 3 + 6M)`` and the new state."""
        x5 = dropout(x5, self.config.input_dropout_keep_prob if self.training else 1.0, generator)
        xw = self._x_projection(x5, self._z_projection(z))
        state = self.decoder.cell.recur(xw, state, generator)
        h = dropout(
            state.h, self.config.output_dropout_keep_prob if self.training else 1.0, generator
        )
        return self.decoder.output(h), state

    def step(
        self,
        x5: Tensor,
        state: LSTMState,
        z: Tensor | None = None,
        generator: torch.Generator | None = None,
    ) -> tuple[MixtureParams, LSTMState]:
        """One decoder step for a batch: input = previous stroke-5 ``(B, 5)`` ⊕ z."""
        y, state = self.step_raw(x5, state, z, generator)
        return split_output(y, self.config.num_mixture), state

    def decode(
        self,
        inputs: Tensor,
        z: Tensor | None = None,
        state: LSTMState | None = None,
        generator: torch.Generator | None = None,
    ) -> tuple[Tensor, LSTMState]:
        """Teacher-forced decoder over ``inputs (B, T, 5)`` (start token first).

        Returns raw outputs ``(B, T, 3 + 6M)`` and the final state.
        """
        batch = inputs.shape[0]
        if state is None:
            state = self.initial_state(z, batch)
        keep_in = self.config.input_dropout_keep_prob if self.training else 1.0
        keep_out = self.config.output_dropout_keep_prob if self.training else 1.0
        xw = self._x_projection(dropout(inputs, keep_in, generator), self._z_projection(z))
        hs = []
        for xw_t in xw.unbind(1):  # unbind: O(T) backward (see Encoder.forward)
            state = self.decoder.cell.recur(xw_t, state, generator)
            hs.append(state.h)
        h = dropout(torch.stack(hs, dim=1), keep_out, generator)
        return self.decoder.output(h), state

    def forward(
        self,
        x5: Tensor,
        lengths: Tensor,
        generator: torch.Generator | None = None,
        sample_z: bool = True,
    ) -> ForwardOutput:
        """Teacher-forced pass over normalised stroke-5 targets ``x5 (B, T, 5)``.

        The decoder reads the start token then ``x5[:, :-1]``; conditional models encode
        ``x5`` (first ``lengths`` rows) and use ``z = mu + σ·ε`` (or ``mu`` when
        ``sample_z`` is False).
        """
        batch = x5.shape[0]
        mu = presig = z = None
        if self.config.conditional:
            mu, presig = self.encode(x5, lengths, generator)
            z = self.reparameterize(EncoderOutput(mu, presig), generator) if sample_z else mu
        start = torch.zeros(batch, 1, 5, device=x5.device, dtype=x5.dtype)
        start[:, :, 2] = 1.0
        inputs = torch.cat([start, x5[:, :-1]], dim=1)
        output, _ = self.decode(inputs, z, generator=generator)
        return ForwardOutput(output, mu, presig, z)

    def losses(
        self, x5: Tensor, lengths: Tensor, generator: torch.Generator | None = None
    ) -> Losses:
        """The raw Sketch-RNN loss terms on a padded batch (Ha & Eck eqs. 9–11).

        ``x5 (B, T, 5)`` are normalised stroke-5 targets padded to ``N_max = T``; rows at
        ``t >= lengths[b]`` are treated as end tokens ``(0, 0, 0, 0, 1)`` whatever they
        hold. L_s sums the offset NLL over the ``lengths`` real rows, L_p the pen
        cross-entropy over all ``N_max`` rows (end tokens included), both ``/ N_max``;
        averaged over the batch.
        """
        lengths = lengths.to(device=x5.device, dtype=torch.long)
        steps = x5.shape[1]
        live = torch.arange(steps, device=x5.device)[None, :] < lengths[:, None]
        end = torch.zeros_like(x5)
        end[..., 4] = 1.0
        targets = torch.where(live[..., None], x5, end)
        out = self(targets, lengths, generator)
        m = self.config.num_mixture
        log_p = offset_log_density(out.output, targets[..., 0], targets[..., 1], m)
        offset = -(log_p * live).sum(dim=1) / steps
        pen_class = targets[..., 2:5].argmax(dim=-1)
        pen_nll = -torch.log_softmax(out.output[..., :3], dim=-1).gather(-1, pen_class[..., None])[
            ..., 0
        ]
        pen = pen_nll.sum(dim=1) / steps
        if out.mu is not None and out.presig is not None:
            # eq. 11: L_KL = -1/(2 N_z) Σ (1 + σ̂ − μ² − exp(σ̂))
            kl = -0.5 * torch.mean(1 + out.presig - out.mu**2 - torch.exp(out.presig), dim=-1)
            kl = kl.mean()
        else:
            kl = torch.zeros((), device=x5.device)
        offset, pen = offset.mean(), pen.mean()
        return Losses(offset + pen, kl, offset, pen)

    # -- persistence -----------------------------------------------------------------

    def save(
        self,
        directory: str | Path,
        *,
        float16: bool = False,
        metadata: dict[str, Any] | None = None,
    ) -> Path:
        """Write ``model.safetensors`` + ``config.json`` into ``directory`` (atomic files).

        ``float16`` stores the weights at half precision (loaded back as float32).
        The config is written last, so a directory with a config always has its weights.
        """
        from safetensors.torch import save as st_save

        out = Path(directory)
        dtype = torch.float16 if float16 else torch.float32
        tensors = {
            k: v.detach().to("cpu", dtype).contiguous() for k, v in self.state_dict().items()
        }
        meta = {**self.metadata, **(metadata or {})}
        write_bytes(out / WEIGHTS_FILE, st_save(tensors, metadata={"format": FORMAT_NAME}))
        write_json(
            out / CONFIG_FILE,
            {
                "format": FORMAT_NAME,
                "format_version": FORMAT_VERSION,
                "dtype": "float16" if float16 else "float32",
                "config": self.config.to_dict(),
                "metadata": meta,
            },
        )
        return out

    @classmethod
    def load(cls, directory: str | Path, device: str | torch.device = "cpu") -> SketchRNN:
        """Load a model saved by :meth:`save`; ModelNotFoundError / ModelFormatError."""
        from safetensors import SafetensorError
        from safetensors.torch import load_file

        path = Path(directory)
        cfg_path, w_path = path / CONFIG_FILE, path / WEIGHTS_FILE
        if not cfg_path.is_file() or not w_path.is_file():
            raise ModelNotFoundError(
                f"{path}: not a Vinci model directory (needs {CONFIG_FILE} and {WEIGHTS_FILE})"
            )
        try:
            doc = json.loads(cfg_path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise ModelFormatError(f"{cfg_path}: unreadable config ({exc})") from None
        if not isinstance(doc, dict) or doc.get("format") != FORMAT_NAME:
            raise ModelFormatError(f"{cfg_path}: not a {FORMAT_NAME} config")
        if doc.get("format_version") != FORMAT_VERSION:
            raise ModelFormatError(
                f"{cfg_path}: format_version {doc.get('format_version')!r} is not supported "
                f"(this Vinci reads {FORMAT_VERSION})"
            )
        try:
            config = SketchRNNConfig.from_dict(dict(doc.get("config") or {}))
        except (TypeError, ValueError) as exc:
            raise ModelFormatError(f"{cfg_path}: bad config ({exc})") from None
        model = cls(config, metadata=doc.get("metadata") or {}, init_weights=False)
        try:
            tensors = load_file(str(w_path))
        except (SafetensorError, OSError) as exc:
            raise ModelFormatError(f"{w_path}: unreadable weights ({exc})") from None
        expected = model.state_dict()
        missing = sorted(set(expected) - set(tensors))
        extra = sorted(set(tensors) - set(expected))
        if missing or extra:
            raise ModelFormatError(
                f"{w_path}: weights do not match the config "
                f"(missing {missing[:3]}, unexpected {extra[:3]})"
            )
        for key, ref in expected.items():
            t = tensors[key]
            if tuple(t.shape) != tuple(ref.shape):
                raise ModelFormatError(
                    f"{w_path}: {key} has shape {tuple(t.shape)}, expected {tuple(ref.shape)}"
                )
            t = t.to(torch.float32)
            if not torch.isfinite(t).all():
                raise ModelFormatError(f"{w_path}: {key} holds NaN or infinite values")
            tensors[key] = t
        model.load_state_dict(tensors)
        model.eval()
        return model.to(device)


# --------------------------------------------------------------------------- densities


def _log_one_minus_tanh2(r: Tensor) -> Tensor:
    """log(1 − tanh(r)²) = −2·log cosh(r), stable for large |r|."""
    a = r.abs()
    return -2.0 * (a + torch.log1p(torch.exp(-2.0 * a)) - math.log(2.0))


def _correlated_quadratic(zx: Tensor, zy: Tensor, r: Tensor) -> Tensor:
    """(zx² + zy² − 2ρ·zx·zy) / (1 − ρ²) with ρ = tanh(r), without cancellation.

    Trained models put ρ within 1e-13 of ±1, where ``1 − ρ`` computed from ρ loses every
    digit; ``1 − |ρ| = 2e/(1 + e)``, ``e = exp(−2|r|)``, keeps them, and
    ``zx² + zy² − 2ρ·zx·zy = (zx − s·zy)² + 2s(1 − |ρ|)·zx·zy`` with ``s = sign ρ``.
    """
    e = torch.exp(-2.0 * r.abs())
    one_m_a = 2.0 * e / (1.0 + e)
    one_p_a = 2.0 / (1.0 + e)
    s = torch.where(r >= 0, 1.0, -1.0).to(zx.dtype)
    d = zx - s * zy
    return (d * d + 2.0 * s * one_m_a * zx * zy) / (one_m_a * one_p_a)


def offset_log_density(y: Tensor, dx: Tensor, dy: Tensor, num_mixture: int) -> Tensor:
    """log Σ_j π_j N(dx, dy | μ_j, σ_j, ρ_j) from raw outputs ``y (…, 3 + 6M)`` (eq. 9).

    In normalised units; computed with log-sum-exp (no epsilon) so it is exact.
    """
    m = num_mixture
    pi, mx, my, lsx, lsy, r = y[..., 3 : 3 + 6 * m].split(m, dim=-1)
    log_pi = torch.log_softmax(pi, dim=-1)
    zx = (dx[..., None] - mx) * torch.exp(-lsx)
    zy = (dy[..., None] - my) * torch.exp(-lsy)
    q = _correlated_quadratic(zx, zy, r)
    log_n = -math.log(2.0 * math.pi) - lsx - lsy - 0.5 * _log_one_minus_tanh2(r) - 0.5 * q
    return torch.logsumexp(log_pi + log_n, dim=-1)


# --------------------------------------------------------------------------- sampling


def _as_seed_list(seed_strokes: Any, n: int) -> list[np.ndarray]:
    """``None`` → no seeds; one stroke-3 array → the same seed for all ``n``; or ``n`` arrays."""
    if seed_strokes is None:
        return [np.zeros((0, 3), dtype=np.float32)] * n
    seed_strokes = getattr(seed_strokes, "strokes", seed_strokes)  # a SketchRecord
    if isinstance(seed_strokes, np.ndarray | torch.Tensor) or (
        len(seed_strokes) and np.ndim(getattr(seed_strokes[0], "strokes", seed_strokes[0])) == 1
    ):
        seed = check_finite(as_stroke3(np.asarray(seed_strokes, dtype=np.float32)))
        return [seed] * n
    seeds = [check_finite(as_stroke3(getattr(s, "strokes", s))) for s in seed_strokes]
    if len(seeds) != n:
        raise ValueError(f"got {len(seeds)} seed sketches for n={n} samples")
    return seeds


def _box_muller(u1: Tensor, u2: Tensor) -> tuple[Tensor, Tensor]:
    """Two independent N(0, 1) draws from two uniforms in [0, 1)."""
    radius = torch.sqrt(-2.0 * torch.log1p(-u1))
    angle = 2.0 * math.pi * u2
    return radius * torch.cos(angle), radius * torch.sin(angle)


def _inverse_cdf(probs: Tensor, u: Tensor) -> Tensor:
    """Index drawn from each row of ``probs`` by the uniform ``u`` (inverse CDF)."""
    cum = torch.cumsum(probs, dim=-1)
    idx = (cum < u[:, None] * cum[:, -1:]).sum(dim=-1)
    return idx.clamp(max=probs.shape[-1] - 1)


def _sample_rows(
    y: Tensor, noise: Tensor, num_mixture: int, temperature: float, greedy: bool
) -> tuple[Tensor, Tensor]:
    """Draw one stroke-5 row per batch item from raw MDN outputs ``y (B, 3 + 6M)``.

    sketch-rnn-js convention: σ scaled by √τ; π and pen softmax at temperature 0.5 + 0.5τ.
    ``noise (B, 4)`` holds the uniforms (component, pen, two for Box–Muller). Greedy mode
    takes the most likely component's mean and the most likely pen state.
    Returns normalised offsets ``(B, 2)`` and pen classes ``(B,)``.
    """
    p = split_output(y, num_mixture)
    rows = torch.arange(y.shape[0], device=y.device)
    if greedy:
        k = p.pi_logits.argmax(dim=-1)
        pen = p.pen_logits.argmax(dim=-1)
        return torch.stack([p.mu_x[rows, k], p.mu_y[rows, k]], dim=-1), pen
    soft = 0.5 + 0.5 * temperature
    k = _inverse_cdf(torch.softmax(p.pi_logits / soft, dim=-1), noise[:, 0])
    pen = _inverse_cdf(torch.softmax(p.pen_logits / soft, dim=-1), noise[:, 1])
    n1, n2 = _box_muller(noise[:, 2], noise[:, 3])
    scale = math.sqrt(temperature)
    sx = torch.exp(p.log_sigma_x[rows, k]) * scale
    sy = torch.exp(p.log_sigma_y[rows, k]) * scale
    rho = p.rho[rows, k]
    dx = p.mu_x[rows, k] + sx * n1
    dy = p.mu_y[rows, k] + sy * (rho * n1 + torch.sqrt(torch.clamp(1 - rho * rho, min=0)) * n2)
    return torch.stack([dx, dy], dim=-1), pen


@torch.no_grad()
def sample(
    model: SketchRNN,
    n: int = 1,
    *,
    seed_strokes: Any = None,
    temperature: float = 0.5,
    greedy: bool = False,
    max_len: int | None = None,
    z: Any = None,
    generator: torch.Generator | None = None,
) -> list[np.ndarray]:
    """Draw ``n`` sketches at once (one decoder step for the whole batch per time step).

    ``seed_strokes``: stroke-3 in pixels (one array for all, or a list of ``n``): it is fed
    through the decoder (continuation) and each returned sketch starts with its seed rows,
    followed by at most ``max_len`` new rows (default ``config.max_seq_len``); each sketch
    stops at its own end token (not included). ``temperature`` τ follows sketch-rnn-js
    (σ·√τ, softmax of π and pen at 0.5 + 0.5τ); ``greedy`` takes modes instead.
    Conditional models use ``z`` (``(z_size,)`` or ``(n, z_size)``) or a prior draw.
    ``generator`` is a CPU ``torch.Generator``: all noise of sketch ``b`` is drawn as row
    ``b`` of one uniform block, so sketch 0 of a batch equals a batch of one with the same
    seed, on any device. Returns float32 stroke-3 arrays in pixels.
    """
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    if not greedy and not (math.isfinite(temperature) and temperature > 0):
        raise ValueError(f"temperature must be > 0, got {temperature}")
    cfg = model.config
    max_len = cfg.max_seq_len if max_len is None else int(max_len)
    if max_len < 1:
        raise ValueError(f"max_len must be >= 1, got {max_len}")
    seeds = _as_seed_list(seed_strokes, n)
    device = model.device
    if generator is None:
        generator = torch.Generator()
        generator.seed()
    z_noise = 2 * cfg.z_size if cfg.conditional and z is None else 0
    noise = torch.rand(n, 4 * max_len + z_noise, generator=generator, dtype=torch.float64)
    noise = noise.to(device=device, dtype=torch.float32)

    zt: Tensor | None = None
    if cfg.conditional:
        if z is None:
            zt = _box_muller(
                noise[:, 4 * max_len : 4 * max_len + cfg.z_size], noise[:, -cfg.z_size :]
            )[0]
        else:
            zt = torch.as_tensor(np.asarray(z, dtype=np.float32), device=device)
            if zt.dim() == 1:
                zt = zt.expand(n, -1)
            if tuple(zt.shape) != (n, cfg.z_size):
                raise ValueError(f"z must have shape ({cfg.z_size},) or ({n}, {cfg.z_size})")
    step_noise = noise[:, : 4 * max_len].view(n, max_len, 4)

    seed_len = torch.tensor([len(s) for s in seeds], device=device)
    longest = int(seed_len.max())
    seed5 = torch.zeros(n, max(longest, 1), 5, device=device)
    for b, s in enumerate(seeds):
        if len(s):
            seed5[b, : len(s)] = torch.from_numpy(
                stroke3_to_stroke5(normalise(s, cfg.scale_factor), end=False)
            )

    was_training = model.training
    model.eval()
    try:
        state = model.initial_state(zt, n)
        x = torch.zeros(n, 5, device=device)
        x[:, 2] = 1.0
        done = torch.zeros(n, dtype=torch.bool, device=device)
        count = torch.zeros(n, dtype=torch.long, device=device)
        rows = torch.arange(n, device=device)
        drawn: list[Tensor] = []
        keep: list[Tensor] = []
        for t in range(longest + max_len):
            y, state = model.step_raw(x, state, zt)
            k = (t - seed_len).clamp(0, max_len - 1)
            offsets, pen = _sample_rows(
                y, step_noise[rows, k], cfg.num_mixture, temperature, greedy
            )
            active = (t >= seed_len) & ~done
            ended = active & (pen == 2)
            new = torch.zeros(n, 5, device=device)
            new[:, 0:2] = offsets
            new[rows, 2 + pen] = 1.0
            drawn.append(new)
            keep.append(active & ~ended)
            count = count + active.long()
            done = done | ended | (count >= max_len)
            if bool(done.all()):
                break
            # Next input: the seed row t while feeding the seed, else the row just drawn.
            if t < longest:
                x = torch.where((t < seed_len)[:, None], seed5[:, t], new)
            else:
                x = new
    finally:
        model.train(was_training)

    all_rows = torch.stack(drawn, dim=1).cpu().numpy()
    all_keep = torch.stack(keep, dim=1).cpu().numpy()
    out = []
    for b in range(n):
        new5 = all_rows[b, all_keep[b]]
        new3 = np.zeros((len(new5), 3), dtype=np.float32)
        new3[:, 0:2] = new5[:, 0:2] * np.float32(cfg.scale_factor)
        new3[:, 2] = new5[:, 3]
        out.append(np.concatenate([seeds[b].astype(np.float32), new3], axis=0))
    return out


# --------------------------------------------------------------------------- scoring


class _Group(NamedTuple):
    """Models of one shape stacked for batched matmuls (index = position in the bank)."""

    index: list[int]
    w: Tensor  # (G, 5 + H, 4H): pen-5 input rows then recurrent rows
    b: Tensor  # (G, 1, 4H)
    w_out: Tensor  # (G, H, 3 + 6M)
    b_out: Tensor  # (G, 1, 3 + 6M)
    h0: Tensor  # (G, 1, H)
    c0: Tensor  # (G, 1, H)
    ln: LNParams | None
    scale: Tensor  # (G, 1)
    forget_bias: float
    num_mixture: int


def _group_key(model: SketchRNN) -> tuple:
    c = model.config
    return (c.dec_rnn_size, c.num_mixture, c.layer_norm, c.forget_bias, str(model.device))


def _build_group(models: list[SketchRNN], index: list[int], dtype: torch.dtype) -> _Group:
    ws, bs, wos, bos, h0s, c0s, lns = [], [], [], [], [], [], []
    for m in models:
        cell = m.decoder.cell
        hidden = cell.hidden_size
        ws.append(torch.cat([cell.weight_ih[:5], cell.weight_hh], dim=0))
        bs.append(cell.bias if cell.bias is not None else torch.zeros(4 * hidden, device=m.device))
        wos.append(m.decoder.output.weight.t())
        bos.append(m.decoder.output.bias)
        # Conditional models are scored at the prior mean z = 0: h0, c0 = tanh(b_init).
        if m.decoder.init is not None:
            hc = torch.tanh(m.decoder.init.bias)
            h0s.append(hc[:hidden])
            c0s.append(hc[hidden:])
        else:
            h0s.append(torch.zeros(hidden, device=m.device))
            c0s.append(torch.zeros(hidden, device=m.device))
        lns.append(cell.ln_params())
    ln = None
    if lns[0] is not None:
        ln = LNParams(*(torch.stack([p[i] for p in lns])[:, None] for i in range(4)))
    cfg = models[0].config

    def cast(t: Tensor) -> Tensor:
        return t.detach().to(dtype)

    return _Group(
        index=index,
        w=cast(torch.stack(ws)),
        b=cast(torch.stack(bs)[:, None]),
        w_out=cast(torch.stack(wos)),
        b_out=cast(torch.stack(bos)[:, None]),
        h0=cast(torch.stack(h0s)[:, None]),
        c0=cast(torch.stack(c0s)[:, None]),
        ln=None if ln is None else LNParams(*(cast(t) for t in ln)),
        scale=torch.tensor(
            [m.config.scale_factor for m in models], device=models[0].device, dtype=dtype
        )[:, None],
        forget_bias=cfg.forget_bias,
        num_mixture=cfg.num_mixture,
    )


def _step_nll(y: Tensor, dx: Tensor, dy: Tensor, pen: Tensor, m: int) -> tuple[Tensor, Tensor]:
    """Per-item offset NLL (normalised units) and pen NLL (temperature 1) of ``(G, B)``."""
    offset = -offset_log_density(y, dx, dy, m)
    log_pen = torch.log_softmax(y[..., :3], dim=-1)
    pen_nll = -log_pen.gather(-1, pen.expand(y.shape[0], -1)[..., None])[..., 0]
    return offset, pen_nll


class ScoringBank:
    """Many decoders scored together: models of the same shape are stacked and run as one.

    Build it once for repeated scoring (the classifier's model bank); :func:`sketch_nll`
    builds one per call. Conditional models are scored as decoders at the prior mean z = 0.
    ``dtype`` float64 (default) keeps the score exact to ~1e-9; float32 is 1.6–2.3× faster
    and agrees to ~3e-5 relative (LSTM round-off over long sketches).
    """

    def __init__(
        self,
        models: Any,
        batch_size: int = 64,
        dtype: torch.dtype = torch.float64,
        max_stack: int = 4,
    ) -> None:
        self.models: list[SketchRNN] = [models] if isinstance(models, SketchRNN) else list(models)
        if not self.models:
            raise ValueError("sketch_nll needs at least one model")
        self.batch_size = int(batch_size)
        groups: dict[tuple, list[int]] = {}
        for i, m in enumerate(self.models):
            groups.setdefault(_group_key(m), []).append(i)
        # Stacks of a few models: their weights stay in cache over the time loop, which
        # measured faster than one stack of all (docs/benchmarks.md).
        chunks = [
            idx[k : k + max_stack] for idx in groups.values() for k in range(0, len(idx), max_stack)
        ]
        with torch.no_grad():
            self.groups = [
                _build_group([self.models[i] for i in idx], idx, dtype) for idx in chunks
            ]

    def __len__(self) -> int:
        return len(self.models)

    @torch.no_grad()
    def nll(self, sketches: Any) -> np.ndarray:
        """Per-step NLL ``(n_models, n_sketches)`` of stroke-3 pixel sketches (float64)."""
        # SketchRecord-like objects are scored by their ``strokes``.
        sk = [check_finite(as_stroke3(getattr(s, "strokes", s))) for s in _sketch_list(sketches)]
        out = np.zeros((len(self.models), len(sk)), dtype=np.float64)
        if not sk:
            return out
        order = np.argsort([len(s) for s in sk], kind="stable")
        for start in range(0, len(sk), self.batch_size):
            chunk = order[start : start + self.batch_size]
            batch = [sk[i] for i in chunk]
            for g in self.groups:
                out[np.ix_(g.index, chunk)] = self._score_group(g, batch)
        return out

    def _score_group(self, g: _Group, sketches: list[np.ndarray]) -> np.ndarray:
        device = g.w.device
        lengths = np.array([len(s) for s in sketches])
        steps = int(lengths.max()) + 1
        batch = len(sketches)
        # targets in pixels (B, T, 3) and pen class (B, T): rows, then the end token.
        xy = np.zeros((batch, steps, 2), dtype=np.float32)
        pen = np.full((batch, steps), 2, dtype=np.int64)
        for b, s in enumerate(sketches):
            xy[b, : len(s)] = s[:, 0:2]
            pen[b, : len(s)] = (s[:, 2] > 0.5).astype(np.int64)
        xy_t = torch.from_numpy(xy).to(device, g.w.dtype)
        pen_t = torch.from_numpy(pen).to(device)
        len_t = torch.from_numpy(lengths).to(device)
        groups = g.w.shape[0]
        hidden = g.h0.shape[-1]
        h = g.h0.expand(groups, batch, hidden).contiguous()
        c = g.c0.expand(groups, batch, hidden).contiguous()
        x = torch.zeros(groups, batch, 5, device=device, dtype=g.w.dtype)
        x[..., 2] = 1.0
        total = torch.zeros(groups, batch, dtype=torch.float64, device=device)
        for t in range(steps):
            gates = torch.baddbmm(g.b, torch.cat([x, h], dim=-1), g.w)
            h, c = lstm_update(gates, c, g.forget_bias, g.ln)
            y = torch.baddbmm(g.b_out, h, g.w_out)
            dx = xy_t[None, :, t, 0] / g.scale
            dy = xy_t[None, :, t, 1] / g.scale
            off, pen_nll = _step_nll(y, dx, dy, pen_t[None, :, t], g.num_mixture)
            live_off = (t < len_t)[None]
            live_pen = (t <= len_t)[None]
            total += (
                torch.where(live_off, off, 0).double() + torch.where(live_pen, pen_nll, 0).double()
            )
            if t + 1 < steps:
                x = torch.zeros(groups, batch, 5, device=device, dtype=g.w.dtype)
                x[..., 0] = dx
                x[..., 1] = dy
                x[..., 2:5] = torch.nn.functional.one_hot(pen_t[:, t], 3).to(x.dtype)[None]
        # pixel-space density: each offset target adds 2·ln s (Jacobian of pixels → units)
        log_s = torch.log(g.scale.double())
        total += 2.0 * log_s * len_t[None].double()
        return (total / (len_t[None].double() + 1)).cpu().numpy()


def _sketch_list(sketches: Any) -> list:
    if isinstance(sketches, np.ndarray) and sketches.dtype != object and sketches.ndim == 2:
        return [sketches]
    if hasattr(sketches, "strokes"):
        return [sketches]
    return list(sketches)


def sketch_nll(models: Any, sketches: Any) -> np.ndarray:
    """The ``vinci score`` likelihood: per-step NLL ``(n_models, n_sketches)`` (float64).

    For a stroke-3 pixel sketch of n rows and a model with scale factor s: targets are the
    n rows as stroke-5 ``(dx/s, dy/s, 1-lift, lift, 0)`` then the end token; inputs are the
    start token then rows 0..n-1. Each target adds its pen NLL (softmax, temperature 1);
    each of the n non-end targets adds the mixture NLL of its offset as a density over
    pixels (normalised NLL + 2·ln s). nll = total / (n + 1). Accepts one model or many,
    one sketch or many; models of equal shape are scored in one stacked pass.
    """
    return ScoringBank(models).nll(sketches)


class IncrementalScorer:
    """Scores a sketch one stroke-3 row at a time under many models (per-env-step costs).

    Keeps each model's decoder state for ``batch`` parallel sketches. ``score(rows)`` returns
    the NLL ``(n_models, batch)`` of the next rows given all rows so far (pixel-space, the
    :func:`sketch_nll` terms) and advances; ``end_nll()`` is the pen NLL of ending now.
    Summing ``score`` over a sketch's rows plus ``end_nll()`` gives ``sketch_nll · (n+1)``.
    """

    def __init__(self, models: Any, batch: int = 1, dtype: torch.dtype = torch.float32) -> None:
        # float32 by default: per-step rewards need speed more than the last 1e-5.
        self.bank = models if isinstance(models, ScoringBank) else ScoringBank(models, dtype=dtype)
        self.batch = int(batch)
        if self.batch < 1:
            raise ValueError(f"batch must be >= 1, got {batch}")
        self.reset()

    @torch.no_grad()
    def reset(self, index: Any = None) -> None:
        """Start new sketches: all of them, or the batch items in ``index``."""
        if index is None:
            self._h = [g.h0.expand(g.w.shape[0], self.batch, -1).clone() for g in self.bank.groups]
            self._c = [g.c0.expand(g.w.shape[0], self.batch, -1).clone() for g in self.bank.groups]
            self._y = [None] * len(self.bank.groups)
            self._x = []
            for k, g in enumerate(self.bank.groups):
                x = torch.zeros(g.w.shape[0], self.batch, 5, device=g.w.device, dtype=g.w.dtype)
                x[..., 2] = 1.0
                self._x.append(x)
                self._advance(k)
            return
        idx = torch.as_tensor(np.atleast_1d(index), dtype=torch.long)
        for k, g in enumerate(self.bank.groups):
            self._h[k][:, idx] = g.h0
            self._c[k][:, idx] = g.c0
            self._x[k][:, idx] = torch.tensor(
                [0.0, 0.0, 1.0, 0.0, 0.0], device=g.w.device, dtype=g.w.dtype
            )
            h, c = self._h[k][:, idx], self._c[k][:, idx]
            gates = torch.baddbmm(g.b, torch.cat([self._x[k][:, idx], h], dim=-1), g.w)
            h, c = lstm_update(gates, c, g.forget_bias, g.ln)
            self._h[k][:, idx], self._c[k][:, idx] = h, c
            self._y[k][:, idx] = torch.baddbmm(g.b_out, h, g.w_out)

    def _advance(self, k: int) -> None:
        g = self.bank.groups[k]
        gates = torch.baddbmm(g.b, torch.cat([self._x[k], self._h[k]], dim=-1), g.w)
        self._h[k], self._c[k] = lstm_update(gates, self._c[k], g.forget_bias, g.ln)
        self._y[k] = torch.baddbmm(g.b_out, self._h[k], g.w_out)

    @torch.no_grad()
    def score(self, rows: Any) -> np.ndarray:
        """NLL of the next stroke-3 pixel rows ``(batch, 3)`` (or ``(3,)``), then advance."""
        r = np.asarray(rows, dtype=np.float32).reshape(-1, 3)
        if len(r) != self.batch:
            raise ValueError(f"expected {self.batch} rows, got {len(r)}")
        check_finite(r)
        out = np.zeros((len(self.bank), self.batch), dtype=np.float64)
        for k, g in enumerate(self.bank.groups):
            device = g.w.device
            xy = torch.from_numpy(r[:, 0:2]).to(device, g.w.dtype)
            pen = torch.from_numpy((r[:, 2] > 0.5).astype(np.int64)).to(device)
            dx, dy = xy[None, :, 0] / g.scale, xy[None, :, 1] / g.scale
            off, pen_nll = _step_nll(self._y[k], dx, dy, pen[None], g.num_mixture)
            nll = off.double() + pen_nll.double() + 2.0 * torch.log(g.scale.double())
            out[g.index] = nll.cpu().numpy()
            x = torch.zeros_like(self._x[k])
            x[..., 0], x[..., 1] = dx, dy
            x[..., 2:5] = torch.nn.functional.one_hot(pen, 3).to(x.dtype)[None]
            self._x[k] = x
            self._advance(k)
        return out

    @torch.no_grad()
    def end_nll(self) -> np.ndarray:
        """Pen NLL ``(n_models, batch)`` of the end token at the current position."""
        out = np.zeros((len(self.bank), self.batch), dtype=np.float64)
        for k, g in enumerate(self.bank.groups):
            log_pen = torch.log_softmax(self._y[k][..., :3], dim=-1)
            out[g.index] = (-log_pen[..., 2]).double().cpu().numpy()
        return out
