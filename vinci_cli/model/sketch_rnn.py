"""Sketch-RNN (Ha & Eck 2017, "A Neural Representation of Sketch Drawings") in PyTorch.

The model is a VAE: a bidirectional LSTM encoder reads a normalised stroke-5 sketch and
gives ``mu`` and ``presig`` (eq. 2: ``sigma = exp(presig / 2)``, ``z = mu + sigma * eps``);
the decoder LSTM starts from ``h0, c0 = tanh(W z + b)`` and reads the previous stroke-5
row concatenated with ``z`` (unconditional models: zero state, no ``z``); its output is a
mixture density network (MDN) of ``num_mixture`` bivariate normals for the offset plus
three pen logits (eqs. 3–6).

The LSTM cells are written here (not ``torch.nn.LSTM``) so that the gate order (i, j, f, o),
the forget bias (+1.0, as TensorFlow's ``BasicLSTMCell`` and sketch-rnn-js) and the state
order are explicit; sketch-rnn-js weights load exactly (:mod:`vinci_cli.model.lstm`). The MDN
head is :mod:`vinci_cli.model.mixture`; drawing is :mod:`vinci_cli.model.sampling`, the
``vinci score`` likelihood :mod:`vinci_cli.model.scoring`. Units: every tensor here is in
*normalised* model units (pixels / ``scale_factor``); sampling and scoring convert from and
to pixels at their boundary.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any, NamedTuple

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file
from safetensors.torch import save as st_save
from torch import Tensor, nn

from vinci_cli.errors import ModelFormatError, ModelNotFoundError
from vinci_cli.fileio import write_bytes, write_json
from vinci_cli.model.class_head import ClassHead
from vinci_cli.model.ideas import IDEAS_FILE, IdeaPolicy, load_ideas, save_ideas
from vinci_cli.model.latents import LATENTS_FILE, LatentBank, load_latents, save_latents
from vinci_cli.model.lstm import (
    LNParams,
    LSTMCell,
    LSTMState,
    dropout,
    fresh_generator,
    lstm_update,
)
from vinci_cli.model.mixture import MixtureParams, offset_log_density, split_output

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
    classes: tuple[str, ...] = ()
    """Class names of a class-conditional model (empty: one class, as in Ha & Eck). The
    paper's models each know one class; with classes, a learned class embedding is
    concatenated to z in the decoder's initial state and in its input at every step, so
    one model draws many classes (the source paper names multi-class drawing as
    Sketch-RNN's weak point)."""
    class_size: int = 32
    """Size of the class embedding (used only with ``classes``)."""
    class_head_rank: int = 0
    """Rank of each class's own correction to the MDN output layer
    (:mod:`vinci_cli.model.class_head`; used only with ``classes``); 0: the classes share
    one head. The paper's one-class models have a head each; the default keeps one shared
    head because rank 64 gained nothing on the drawer and a full matrix a class is over
    the size budget (docs/pretrain.md)."""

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
        object.__setattr__(self, "classes", tuple(self.classes))
        if self.classes:
            if not self.conditional:
                raise ValueError("class-conditional models need conditional = true (a VAE)")
            if len(set(self.classes)) != len(self.classes) or not all(
                isinstance(c, str) and c for c in self.classes
            ):
                raise ValueError("classes must be distinct non-empty names")
            if not isinstance(self.class_size, int) or self.class_size < 1:
                raise ValueError(f"class_size must be a positive integer, got {self.class_size!r}")
        rank = self.class_head_rank
        if not isinstance(rank, int) or isinstance(rank, bool) or rank < 0:
            raise ValueError(f"class_head_rank must be an integer >= 0, got {rank!r}")
        if not (math.isfinite(self.scale_factor) and self.scale_factor > 0):
            raise ValueError(f"scale_factor must be a positive number, got {self.scale_factor!r}")

    @property
    def cond_size(self) -> int:
        """Width of the decoder's conditioning vector: z, then the class embedding."""
        return (self.z_size if self.conditional else 0) + (self.class_size if self.classes else 0)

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
        if fw.fusable and bw.fusable:
            # torch's fused kernel, one call per direction; each direction's h at its own
            # last row (padding after it never reaches that h).
            zero = fw.zero_state(x5.shape[0], x5.device)
            last = (lengths - 1)[:, None, None].expand(-1, 1, fw.hidden_size)
            h_fw = fw.sequence(x5, zero)[0].gather(1, last)[:, 0]
            h_bw = bw.sequence(_reverse_padded(x5, lengths), zero)[0].gather(1, last)[:, 0]
            h = torch.cat([h_fw, h_bw], dim=-1)
            return EncoderOutput(self.mu(h), self.presig(h))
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


class Decoder(nn.Module):
    """The decoder LSTM (plain or layer-norm) with the MDN output layer.

    ``init`` maps z to the initial state (conditional models only): the first H outputs
    are h0, the next H are c0, both through tanh.
    """

    def __init__(self, config: SketchRNNConfig, init: bool = True) -> None:
        super().__init__()
        size = config.dec_rnn_size
        in_size = 5 + config.cond_size
        self.cell = LSTMCell(
            in_size,
            size,
            forget_bias=config.forget_bias,
            layer_norm=config.layer_norm,
            keep_prob=config.recurrent_dropout_keep_prob,
            init=init,
        )
        self.init = nn.Linear(config.cond_size, 2 * size) if config.conditional else None
        self.output = nn.Linear(size, config.output_size)
        self.class_head = (ClassHead(len(config.classes), size, config.output_size,
                                     config.class_head_rank)
                           if config.class_head_rank and config.classes else None)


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
        self.latents: LatentBank | None = None
        """Posterior means to draw z from instead of the prior (:mod:`vinci_cli.model.latents`);
        saved beside the weights."""
        self.ideas: IdeaPolicy | None = None
        """A learnt choice of class given the start (:mod:`vinci_cli.model.ideas`), used when
        no class is asked for; saved beside the weights."""
        self.encoder = Encoder(self.config, init=False) if self.config.conditional else None
        self.decoder = Decoder(self.config, init=False)
        self.class_embedding = (
            nn.Embedding(len(self.config.classes), self.config.class_size)
            if self.config.classes
            else None
        )
        if init_weights:
            self.reset_parameters(generator)

    def reset_parameters(self, generator: torch.Generator | None = None) -> None:
        """Initialise every weight from ``generator``: LSTM cells as :class:`LSTMCell`,
        linear layers uniform in ±1/√fan_in (torch's default), all reproducibly."""
        generator = generator or fresh_generator()
        with torch.no_grad():
            for module in self.modules():
                if isinstance(module, LSTMCell | ClassHead):
                    module.reset_parameters(generator)
                elif isinstance(module, nn.Linear):
                    bound = 1.0 / math.sqrt(module.in_features)
                    nn.init.uniform_(module.weight, -bound, bound, generator=generator)
                    nn.init.uniform_(module.bias, -bound, bound, generator=generator)
                elif isinstance(module, nn.Embedding):  # N(0, 1), torch's default
                    nn.init.normal_(module.weight, generator=generator)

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

    def label_index(self, name: str) -> int:
        """The index of class ``name`` (ValueError naming the known classes)."""
        try:
            return self.config.classes.index(name)
        except ValueError:
            known = ", ".join(self.config.classes) or "none: this model has no classes"
            raise ValueError(f"unknown class {name!r} (known: {known})") from None

    def condition(self, z: Tensor | None, labels: Tensor | None = None) -> Tensor | None:
        """The decoder's conditioning vector: ``z`` then the class embedding of ``labels``.

        Every decoder method's ``z`` argument takes this vector; for a model without
        classes it is ``z`` itself.
        """
        if self.class_embedding is None:
            if labels is not None:
                raise ValueError("this Sketch-RNN has no classes")
            return z
        if labels is None:
            raise ValueError("a class-conditional Sketch-RNN needs class labels")
        if z is None:
            raise ValueError("a conditional Sketch-RNN needs z")
        labels = torch.as_tensor(labels, device=self.device, dtype=torch.long)
        return torch.cat([z, self.class_embedding(labels).expand(z.shape[0], -1)], dim=-1)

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

    def _output(self, h: Tensor, labels: Tensor | None) -> Tensor:
        """The MDN head's raw output; a model with class heads adds its class's correction."""
        y = self.decoder.output(h)
        if self.decoder.class_head is None:
            return y
        if labels is None:
            raise ValueError("a model with class heads needs class labels to decode "
                             "(or bind one class first)")
        return y + self.decoder.class_head(h, labels)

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
        labels: Tensor | None = None,
    ) -> tuple[Tensor, LSTMState]:
        """One decoder step; raw MDN output ``(B, 3 + 6M)`` and the new state. ``z`` is the
        conditioning vector (:meth:`condition`); ``labels`` the classes (class heads only)."""
        x5 = dropout(x5, self.config.input_dropout_keep_prob if self.training else 1.0, generator)
        xw = self._x_projection(x5, self._z_projection(z))
        state = self.decoder.cell.recur(xw, state, generator)
        h = dropout(
            state.h, self.config.output_dropout_keep_prob if self.training else 1.0, generator
        )
        return self._output(h, labels), state

    def step(
        self,
        x5: Tensor,
        state: LSTMState,
        z: Tensor | None = None,
        generator: torch.Generator | None = None,
        labels: Tensor | None = None,
    ) -> tuple[MixtureParams, LSTMState]:
        """One decoder step for a batch: input = previous stroke-5 ``(B, 5)`` ⊕ z."""
        y, state = self.step_raw(x5, state, z, generator, labels)
        return split_output(y, self.config.num_mixture), state

    def decode(
        self,
        inputs: Tensor,
        z: Tensor | None = None,
        state: LSTMState | None = None,
        generator: torch.Generator | None = None,
        labels: Tensor | None = None,
    ) -> tuple[Tensor, LSTMState]:
        """Teacher-forced decoder over ``inputs (B, T, 5)`` (start token first).

        Returns raw outputs ``(B, T, 3 + 6M)`` and the final state (``labels``: the
        classes, for a model with class heads).
        """
        batch = inputs.shape[0]
        if state is None:
            state = self.initial_state(z, batch)
        keep_in = self.config.input_dropout_keep_prob if self.training else 1.0
        keep_out = self.config.output_dropout_keep_prob if self.training else 1.0
        inputs = dropout(inputs, keep_in, generator)
        cell = self.decoder.cell
        if cell.fusable:
            full = inputs if z is None else torch.cat(
                [inputs, z.unsqueeze(1).expand(-1, inputs.shape[1], -1)], dim=-1)
            h, state = cell.sequence(full, state)
            return self._output(dropout(h, keep_out, generator), labels), state
        xw = self._x_projection(inputs, self._z_projection(z))
        hs = []
        for xw_t in xw.unbind(1):  # unbind: O(T) backward (see Encoder.forward)
            state = self.decoder.cell.recur(xw_t, state, generator)
            hs.append(state.h)
        h = dropout(torch.stack(hs, dim=1), keep_out, generator)
        return self._output(h, labels), state

    def forward(
        self,
        x5: Tensor,
        lengths: Tensor,
        generator: torch.Generator | None = None,
        sample_z: bool = True,
        labels: Tensor | None = None,
    ) -> ForwardOutput:
        """Teacher-forced pass over normalised stroke-5 targets ``x5 (B, T, 5)``.

        The decoder reads the start token then ``x5[:, :-1]``; conditional models encode
        ``x5`` (first ``lengths`` rows) and use ``z = mu + σ·ε`` (or ``mu`` when
        ``sample_z`` is False); class-conditional models also take the class ``labels (B,)``.
        """
        batch = x5.shape[0]
        mu = presig = z = None
        if self.config.conditional:
            mu, presig = self.encode(x5, lengths, generator)
            z = self.reparameterize(EncoderOutput(mu, presig), generator) if sample_z else mu
        start = torch.zeros(batch, 1, 5, device=x5.device, dtype=x5.dtype)
        start[:, :, 2] = 1.0
        inputs = torch.cat([start, x5[:, :-1]], dim=1)
        output, _ = self.decode(inputs, self.condition(z, labels), generator=generator,
                                labels=labels)
        return ForwardOutput(output, mu, presig, z)

    def losses(
        self,
        x5: Tensor,
        lengths: Tensor,
        generator: torch.Generator | None = None,
        labels: Tensor | None = None,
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
        out = self(targets, lengths, generator, labels=labels)
        # Under bf16 autocast the head and the encoder answer in bf16; the loss terms are
        # computed in fp32 (a no-op in fp32 training).
        y = out.output.float()
        m = self.config.num_mixture
        log_p = offset_log_density(y, targets[..., 0], targets[..., 1], m)
        offset = -(log_p * live).sum(dim=1) / steps
        pen_class = targets[..., 2:5].argmax(dim=-1)
        pen_nll = -torch.log_softmax(y[..., :3], dim=-1).gather(-1, pen_class[..., None])[
            ..., 0
        ]
        pen = pen_nll.sum(dim=1) / steps
        if out.mu is not None and out.presig is not None:
            mu, presig = out.mu.float(), out.presig.float()
            # eq. 11: L_KL = -1/(2 N_z) Σ (1 + σ̂ − μ² − exp(σ̂))
            kl = -0.5 * torch.mean(1 + presig - mu**2 - torch.exp(presig), dim=-1)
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
        """Write ``model.safetensors`` (+ ``latents.safetensors`` when the model has a latent
        bank, ``ideas.safetensors`` when it has an idea policy) + ``config.json`` into
        ``directory`` (atomic files).

        ``float16`` stores the weights at half precision (loaded back as float32).
        The config is written last, so a directory with a config always has its weights.
        """
        out = Path(directory)
        dtype = torch.float16 if float16 else torch.float32
        tensors = {
            k: v.detach().to("cpu", dtype).contiguous() for k, v in self.state_dict().items()
        }
        meta = {**self.metadata, **(metadata or {})}
        write_bytes(out / WEIGHTS_FILE, st_save(tensors, metadata={"format": FORMAT_NAME}))
        if self.latents is not None:
            save_latents(out, self.latents)
        elif (out / LATENTS_FILE).exists():
            (out / LATENTS_FILE).unlink()  # a stale bank must not pair with new weights
        if self.ideas is not None:
            save_ideas(out, self.ideas)
        elif (out / IDEAS_FILE).exists():
            (out / IDEAS_FILE).unlink()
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
        if config.conditional:
            model.latents = load_latents(path, config.z_size, len(config.classes))
        if config.classes:
            model.ideas = load_ideas(path, len(config.classes))
        model.eval()
        return model.to(device)


