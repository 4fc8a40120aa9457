"""The environment's encoders: the frozen Sketch-RNN encoder's latent of the strokes so far.

The paper's state is the encoder's ``mu`` of the whole sketch, re-encoded every step
(:class:`BidirectionalEncoder`, exact; its cost grows with the sketch). The default
:class:`StreamingEncoder` keeps the cost per step constant: the forward LSTM advances one row
per step, and the backward LSTM reads the newest ``stream_window`` rows and then the first
``stream_head`` ones (exact while the sketch has at most their sum; docs/environment.md).
Both step the encoder's cells as plain tensors through the one LSTM step
(:func:`vinci_cli.model.lstm.lstm_update`).
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray

from vinci_cli._register import ENV_ID
from vinci_cli.errors import InputError, ModelNotFoundError, NotBuiltError
from vinci_cli.model import store
from vinci_cli.model.classes import bind_class, fit_labels, has_classes
from vinci_cli.model.lstm import lstm_update
from vinci_cli.model.sampling import decoder_view
from vinci_cli.sketch.strokes import START_TOKEN, normalise, stroke3_to_stroke5


class Encoder:
    """Maps the normalised stroke-5 history to the latent ``mu`` (numpy float32)."""

    z_size = 0

    def reset(self, rows: NDArray[np.float32]) -> NDArray[np.float32]:
        raise NotImplementedError

    def push(self, row: NDArray[np.float32]) -> NDArray[np.float32]:
        raise NotImplementedError

    def latent_bound(self) -> NDArray[np.float32]:
        return np.zeros(0, dtype=np.float32)


class NoEncoder(Encoder):
    def reset(self, rows: NDArray[np.float32]) -> NDArray[np.float32]:
        return np.zeros(0, dtype=np.float32)

    push = reset  # type: ignore[assignment]


def frozen_encoder(model: Any) -> torch.nn.Module:
    encoder = getattr(model, "encoder", None)
    if encoder is None:
        raise InputError(
            f"{ENV_ID}: the model has no encoder (decoder-only); the observation needs "
            "a conditional Sketch-RNN (or use encoder='none')"
        )
    for part in ("fw", "bw", "mu"):
        if not hasattr(encoder, part):
            raise InputError(
                f"{ENV_ID}: the model's encoder has no '{part}'; the env needs the "
                "Sketch-RNN BiLSTM encoder (fw/bw cells and the mu projection)"
            )
    # a private CPU copy: the env never changes the caller's model (mode, grads, device)
    frozen = copy.deepcopy(encoder).to("cpu").float().eval()
    frozen.requires_grad_(False)
    return frozen


class EncoderCells:
    """The encoder's two LSTM cells as plain tensors for fast batch-1 steps.

    Each step is one ``addmm`` and :func:`vinci_cli.model.lstm.lstm_update`, the step the
    model itself uses (TF gate order i, j, f, o; forget bias; layer norm when the cell has
    it). Direction 0 = forward, 1 = backward.
    """

    def __init__(self, encoder: torch.nn.Module) -> None:
        self.encoder = encoder
        self.cells = (encoder.fw, encoder.bw)
        self.hidden = int(encoder.fw.hidden_size)
        self.w_hh = [c.weight_hh for c in self.cells]
        self.ln = [c.ln_params() for c in self.cells]
        self.forget_bias = float(encoder.fw.forget_bias)
        # plain cells: the forget bias folded into the projection (lstm_update's fast path)
        self._fold = torch.zeros(4 * self.hidden)
        if self.ln[0] is None:
            self._fold[2 * self.hidden : 3 * self.hidden] = self.forget_bias
            self.forget_bias = 0.0
        self._w_hh2: torch.Tensor | None = None

    def zero(self) -> tuple[torch.Tensor, torch.Tensor]:
        z = torch.zeros(1, self.hidden)
        return z, z.clone()

    def project(self, rows: torch.Tensor, d: int) -> torch.Tensor:
        """Input projections ``x·W_ih + b`` of ``rows (T, 5)`` for direction ``d``."""
        return self.cells[d].input_projection(rows) + self._fold

    def run(
        self, xw: torch.Tensor, d: int, state: tuple[torch.Tensor, torch.Tensor] | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Advance direction ``d`` over the projected rows ``xw (T, 4H)``; return (h, c)."""
        h, c = state if state is not None else self.zero()
        w_hh, ln = self.w_hh[d], self.ln[d]
        for t in range(len(xw)):
            h, c = lstm_update(torch.addmm(xw[t : t + 1], h, w_hh), c, self.forget_bias, ln)
        return h, c

    def run_both(self, xw_fw: torch.Tensor, xw_bw: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """Both directions over ``T`` projected rows each, batched into one matmul per
        step; returns the final ``h`` of each (same maths as two :meth:`run` calls)."""
        if self.ln[0] is not None:  # per-direction layer-norm gains: two plain runs
            return self.run(xw_fw, 0)[0], self.run(xw_bw, 1)[0]
        if self._w_hh2 is None:
            self._w_hh2 = torch.stack(self.w_hh)
        xw = torch.stack([xw_fw, xw_bw])[:, :, None, :]  # (2, T, 1, 4H)
        h = torch.zeros(2, 1, self.hidden)
        c = torch.zeros(2, 1, self.hidden)
        for t in range(xw.shape[1]):
            h, c = lstm_update(torch.baddbmm(xw[:, t], h, self._w_hh2), c, self.forget_bias)
        return h[0], h[1]

    def mu(self, h_fw: torch.Tensor, h_bw: torch.Tensor) -> NDArray[np.float32]:
        out = self.encoder.mu(torch.cat([h_fw, h_bw], dim=-1))[0]
        return out.numpy().astype(np.float32, copy=True)


class BidirectionalEncoder(Encoder):
    """The paper's state: re-encode the whole history with the BiLSTM at every step."""

    def __init__(self, model: Any, z_size: int) -> None:
        self.encoder = frozen_encoder(model)
        self.cells = EncoderCells(self.encoder)
        self.z_size = z_size
        self._hist = torch.zeros((256, 5), dtype=torch.float32)
        self._xw_bw = torch.zeros((256, 4 * self.cells.hidden), dtype=torch.float32)
        self._n = 0
        self._check()

    def _check(self) -> None:
        """The fast cells must reproduce the model's own encoder (else use the module)."""
        gen = torch.Generator().manual_seed(0)
        rows = torch.randn((7, 5), generator=gen)
        with torch.no_grad():
            want = self.encoder(rows[None], torch.tensor([7])).mu[0].numpy()
            h_fw, _ = self.cells.run(self.cells.project(rows, 0), 0)
            h_bw, _ = self.cells.run(self.cells.project(rows.flip(0), 1), 1)
            got = self.cells.mu(h_fw, h_bw)
        if not np.allclose(got, want, atol=1e-4, rtol=1e-4):
            self.cells.fast = False

    def latent_bound(self) -> NDArray[np.float32]:
        mu = self.encoder.mu
        with torch.no_grad():
            bound = mu.weight.abs().sum(dim=1) + (mu.bias.abs() if mu.bias is not None else 0)
        return (bound.numpy() * 1.001 + 1e-3).astype(np.float32)  # float32 rounding slack

    def _append(self, rows: NDArray[np.float32]) -> None:
        need = self._n + len(rows)
        if need > len(self._hist):
            size = max(need, 2 * len(self._hist))
            hist = torch.zeros((size, 5), dtype=torch.float32)
            hist[: self._n] = self._hist[: self._n]
            xw = torch.zeros((size, self._xw_bw.shape[1]), dtype=torch.float32)
            xw[: self._n] = self._xw_bw[: self._n]
            self._hist, self._xw_bw = hist, xw
        new = torch.from_numpy(np.ascontiguousarray(rows, dtype=np.float32))
        self._hist[self._n : need] = new
        with torch.no_grad():
            self._xw_bw[self._n : need] = self.cells.project(new, 1)
        self._n = need

    def _encode(self) -> NDArray[np.float32]:
        n = self._n
        if n == 0:
            return np.zeros(self.z_size, dtype=np.float32)  # the empty sketch: the prior mean
        with torch.no_grad():
            xw_fw = self.cells.project(self._hist[:n], 0)
            h_fw, h_bw = self.cells.run_both(xw_fw, self._xw_bw[:n].flip(0))
            return self.cells.mu(h_fw, h_bw)

    def reset(self, rows: NDArray[np.float32]) -> NDArray[np.float32]:
        self._n = 0
        self._append(rows)
        return self._encode()

    def push(self, row: NDArray[np.float32]) -> NDArray[np.float32]:
        self._append(row[None])
        return self._encode()


class StreamingEncoder(BidirectionalEncoder):
    """Constant cost per step. The forward LSTM advances one row per step (exact). The
    backward LSTM, which reads the sketch from its last row to its first, reads the
    ``tail`` newest rows and then the ``head`` first rows, skipping the middle (exact while
    the sketch has at most ``tail + head`` rows). The head matters most: the backward
    state ends on the sketch's first rows, and an LSTM forgets what it read long ago.
    """

    def __init__(self, model: Any, z_size: int, tail: int, head: int) -> None:
        super().__init__(model, z_size)
        self.tail, self.head = tail, head
        self._fw = self.cells.zero()

    def _encode(self) -> NDArray[np.float32]:
        n = self._n
        if n == 0:
            return np.zeros(self.z_size, dtype=np.float32)
        xw = self._xw_bw
        if n <= self.tail + self.head:
            seq = xw[:n].flip(0)
        else:
            seq = torch.cat([xw[n - self.tail : n].flip(0), xw[: self.head].flip(0)])
        with torch.no_grad():
            h_bw, _ = self.cells.run(seq, 1)
            return self.cells.mu(self._fw[0], h_bw)

    def _advance(self, start: int) -> None:
        with torch.no_grad():
            xw = self.cells.project(self._hist[start : self._n], 0)
            self._fw = self.cells.run(xw, 0, self._fw)

    def reset(self, rows: NDArray[np.float32]) -> NDArray[np.float32]:
        self._fw = self.cells.zero()
        self._n = 0
        self._append(rows)
        self._advance(0)
        return self._encode()

    def push(self, row: NDArray[np.float32]) -> NDArray[np.float32]:
        self._append(row[None])
        self._advance(self._n - 1)
        return self._encode()


def load_encoder_model(model: Any) -> Any:
    if model is not None and not isinstance(model, str):
        return model
    spec = "default" if model is None else model
    try:
        return store.load_model(spec)
    except (ModelNotFoundError, NotBuiltError) as exc:
        raise ModelNotFoundError(
            f"{ENV_ID}: the encoder model {spec!r} is not available: {exc} "
            "(the env takes model=a SketchRNN or a model name, or encoder='none')"
        ) from exc


class DrawerStateEncoder(Encoder):
    """The drawer decoder's hidden state ``h`` after reading the sketch so far (``encoder=
    "drawer"``): the state from which the drawer would draw the next stroke, so an actor
    on it can start as the drawer itself (DDPG's ``actor="head"``).

    VAEs are read at the prior mean ``z = 0``. A class-conditional drawer reads the sketch
    as one class per episode, chosen at ``reset``: on a blank page drawn from ``rng`` (the
    env's ``np_random``, seeded by ``reset(seed=...)``), after a seed the class that fits
    the seed best (:func:`~vinci_cli.model.classes.fit_labels`). The seed is read as the
    decoder reads seeds when it continues them (:func:`~vinci_cli.model.sampling.decoder_view`).
    """

    def __init__(self, model: Any) -> None:
        cfg = model.config
        if cfg.layer_norm:
            raise InputError(f"{ENV_ID}: encoder='drawer' needs a plain (not layer-norm) "
                             "decoder")
        self.model = copy.deepcopy(model).to("cpu").float().eval()
        self.model.requires_grad_(False)
        self.z_size = int(cfg.dec_rnn_size)
        self.scale = float(cfg.scale_factor)
        self.rng = np.random.default_rng(0)
        self.label: int | None = None
        self._bound: dict[int, Any] = {}
        self._fits: dict[bytes, int] = {}
        self._z = torch.zeros(1, cfg.z_size) if cfg.conditional else None

    def latent_bound(self) -> NDArray[np.float32]:
        return np.ones(self.z_size, dtype=np.float32)  # h = o · tanh(c) lies in (-1, 1)

    def _decoder(self, label: int | None) -> Any:
        if label is None:
            return self.model
        if label not in self._bound:
            self._bound[label] = bind_class(self.model, label)
        return self._bound[label]

    def _choose(self, seed3: NDArray[np.float32]) -> int | None:
        if not has_classes(self.model):
            return None
        if not len(seed3):
            return int(self.rng.integers(len(self.model.config.classes)))
        key = seed3.tobytes()
        if key not in self._fits:
            self._fits[key] = fit_labels(self.model, seed3)
        return self._fits[key]

    @torch.no_grad()
    def _step(self, row5: NDArray[np.float32]) -> NDArray[np.float32]:
        x = torch.from_numpy(np.asarray(row5, dtype=np.float32).reshape(1, 5))
        _, self._state = self._dec.step_raw(x, self._state, self._z)
        return self._state.h[0].numpy().astype(np.float32, copy=True)

    @torch.no_grad()
    def reset(self, rows: NDArray[np.float32]) -> NDArray[np.float32]:
        seed3 = np.asarray(rows, dtype=np.float32).reshape(-1, 5)[:, [0, 1, 3]].copy()
        seed3[:, 0:2] *= np.float32(self.scale)
        view = decoder_view(seed3)
        self.label = self._choose(view)
        self._dec = self._decoder(self.label)
        self._state = self._dec.initial_state(self._z, 1)
        h = self._step(np.array(START_TOKEN, dtype=np.float32))
        if len(view):
            for row in stroke3_to_stroke5(normalise(view, self.scale), end=False):
                h = self._step(row)
        return h

    def push(self, row: NDArray[np.float32]) -> NDArray[np.float32]:
        return self._step(row)
