"""The one LSTM step of Vinci: TensorFlow's gate order (i, j, f, o) and forget bias.

Sketch-RNN (Ha & Eck 2017) was written in TensorFlow, and sketch-rnn-js weights follow
``BasicLSTMCell``: ``z = x·W_x + h·W_h + b`` split into ``i, j, f, o``,
``c' = c·σ(f + forget_bias) + σ(i)·tanh(j)``, ``h' = tanh(c')·σ(o)`` (Hochreiter &
Schmidhuber 1997; forget bias 1.0 as Gers et al. 2000 and TensorFlow). The model's encoder
and decoder, the environment's encoders and the DDPG actor and critic all step through
:func:`lstm_update`, so imported weights mean the same thing everywhere. It is written here
rather than taken from ``torch.nn.LSTM``, whose gate order is (i, f, g, o) with no forget
bias, so that sketch-rnn-js weights load without permuting and the layer-norm variant and
recurrent dropout of magenta's cells fit in the same step.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import Tensor, nn

LN_EPSILON = 1e-3  # magenta's layer_norm epsilon


class LSTMState(NamedTuple):
    """LSTM state; always (h, c) in this order, whatever the cell."""

    h: Tensor
    c: Tensor


def fresh_generator() -> torch.Generator:
    gen = torch.Generator()
    gen.seed()
    return gen


def dropout(x: Tensor, keep_prob: float, generator: torch.Generator | None) -> Tensor:
    """Inverted dropout with an explicit generator (torch's own takes none)."""
    if keep_prob >= 1.0:
        return x
    mask = torch.rand(x.shape, generator=generator, device=x.device, dtype=x.dtype) < keep_prob
    return x * mask / keep_prob


def layer_norm(x: Tensor, gain: Tensor, bias: Tensor) -> Tensor:
    """Layer norm over the last dim (magenta's layer_norm: eps inside the sqrt)."""
    mean = x.mean(dim=-1, keepdim=True)
    var = ((x - mean) ** 2).mean(dim=-1, keepdim=True)
    return (x - mean) * torch.rsqrt(var + LN_EPSILON) * gain + bias


class LNParams(NamedTuple):
    """Layer-norm gains/biases of an LN-LSTM, shaped to broadcast over (…, 4, H) / (…, H)."""

    gain: Tensor
    bias: Tensor
    c_gain: Tensor
    c_bias: Tensor


def lstm_update(
    gates: Tensor,
    c: Tensor,
    forget_bias: float,
    ln: LNParams | None = None,
    keep_prob: float = 1.0,
    generator: torch.Generator | None = None,
) -> LSTMState:
    """One LSTM update from the gate pre-activations ``gates = x·Wx + h·Wh (+ b)``.

    Gates split in TensorFlow's order i, j, f, o:
    ``c' = c·σ(f + forget_bias) + σ(i)·drop(tanh(j))``, ``h' = tanh(c')·σ(o)``; the
    layer-norm variant normalises each gate block and ``c'`` before its tanh (Ba et al. 2016,
    as magenta's LayerNormLSTMCell). Recurrent dropout drops the candidate ``tanh(j)``
    (Semeniuta et al. 2016), never the state. Works for any leading batch dims.
    """
    hidden = c.shape[-1]
    if ln is None and keep_prob >= 1.0 and forget_bias == 0.0:
        # the hot path of batch-1 steps (env encoders) and DDPG, whose forget bias is folded
        # into b: one sigmoid over all four blocks (j's slot unused) costs less than the
        # Python dispatch of three separate ones
        sig = torch.sigmoid(gates)
        si, _, sf, so = sig.split(hidden, dim=-1)
        new_c = torch.addcmul(c * sf, si, torch.tanh(gates[..., hidden : 2 * hidden]))
        return LSTMState(torch.tanh(new_c) * so, new_c)
    if ln is not None:
        gates = layer_norm(gates.unflatten(-1, (4, hidden)), ln.gain, ln.bias).flatten(-2)
    i, j, f, o = gates.split(hidden, dim=-1)
    g = dropout(torch.tanh(j), keep_prob, generator)
    new_c = c * torch.sigmoid(f + forget_bias) + torch.sigmoid(i) * g
    cc = layer_norm(new_c, ln.c_gain, ln.c_bias) if ln is not None else new_c
    new_h = torch.tanh(cc) * torch.sigmoid(o)
    return LSTMState(new_h, new_c)


class LSTMCell(nn.Module):
    """An LSTM cell with explicit TF gate order (i, j, f, o) and forget bias.

    Weights: ``weight_ih (input, 4H)``, ``weight_hh (H, 4H)`` and ``bias (4H)`` (plain cell)
    or the layer-norm ``ln_gain/ln_bias (4H)``, ``ln_c_gain/ln_c_bias (H)`` (LN cell, no
    separate bias, as magenta's LayerNormLSTMCell). State is :class:`LSTMState` (h, c).
    """

    def __init__(
        self,
        input_size: int,
        hidden_size: int,
        *,
        forget_bias: float = 1.0,
        layer_norm: bool = False,
        keep_prob: float = 1.0,
        init: bool = True,
        generator: torch.Generator | None = None,
    ) -> None:
        super().__init__()
        self.input_size = input_size
        self.hidden_size = hidden_size
        self.forget_bias = forget_bias
        self.layer_norm = layer_norm
        self.keep_prob = keep_prob
        h4 = 4 * hidden_size
        self.weight_ih = nn.Parameter(torch.empty(input_size, h4))
        self.weight_hh = nn.Parameter(torch.empty(hidden_size, h4))
        if layer_norm:
            self.ln_gain = nn.Parameter(torch.ones(h4))
            self.ln_bias = nn.Parameter(torch.zeros(h4))
            self.ln_c_gain = nn.Parameter(torch.ones(hidden_size))
            self.ln_c_bias = nn.Parameter(torch.zeros(hidden_size))
            self.register_parameter("bias", None)
        else:
            self.bias = nn.Parameter(torch.zeros(h4))
        if init:  # skipped when weights are about to be loaded (the QR init is slow)
            self.reset_parameters(generator)

    def reset_parameters(self, generator: torch.Generator | None = None) -> None:
        """Xavier-uniform input kernel, orthogonal recurrent blocks (magenta's init), zero bias.

        ``generator`` None draws from a fresh entropy-seeded generator (never the global one).
        """
        generator = generator or fresh_generator()
        with torch.no_grad():
            nn.init.xavier_uniform_(self.weight_ih, generator=generator)
            for k in range(4):
                block = torch.empty(self.hidden_size, self.hidden_size)
                nn.init.orthogonal_(block, generator=generator)
                self.weight_hh[:, k * self.hidden_size : (k + 1) * self.hidden_size] = block
            if self.bias is not None:
                self.bias.zero_()

    def ln_params(self) -> LNParams | None:
        if not self.layer_norm:
            return None
        hidden = self.hidden_size
        return LNParams(
            self.ln_gain.view(4, hidden),
            self.ln_bias.view(4, hidden),
            self.ln_c_gain,
            self.ln_c_bias,
        )

    def input_projection(self, x: Tensor) -> Tensor:
        """``x·W_ih (+ b)`` for any leading dims (precomputed once for a whole sequence)."""
        out = x @ self.weight_ih
        return out + self.bias if self.bias is not None else out

    def recur(
        self, xw: Tensor, state: LSTMState, generator: torch.Generator | None = None
    ) -> LSTMState:
        """Advance one step from a precomputed input projection ``xw``."""
        gates = xw + state.h @ self.weight_hh
        keep = self.keep_prob if self.training else 1.0
        return lstm_update(gates, state.c, self.forget_bias, self.ln_params(), keep, generator)

    def forward(
        self, x: Tensor, state: LSTMState, generator: torch.Generator | None = None
    ) -> LSTMState:
        return self.recur(self.input_projection(x), state, generator)

    @property
    def fusable(self) -> bool:
        """Whether :meth:`sequence` can run on torch's fused kernel (no layer norm, and no
        recurrent dropout in training mode: the kernel has neither)."""
        return not self.layer_norm and (self.keep_prob >= 1.0 or not self.training)

    def sequence(self, x: Tensor, state: LSTMState) -> tuple[Tensor, LSTMState]:
        """Run a whole batch-first sequence ``x (B, T, input)`` from ``state``.

        The same update as :meth:`recur` step by step, but on ``torch.lstm`` (one C++/cuDNN
        call instead of T Python steps: the speed of pre-training). Its gate order is
        (i, f, g, o) with no forget bias, so the TF blocks (i, j, f, o) are permuted and the
        forget bias folded into the bias; autograd flows back through the permutation.
        Returns all h ``(B, T, H)`` and the final state. Needs :attr:`fusable`.
        """
        if not self.fusable:
            raise ValueError("this LSTM cell has layer norm or active recurrent dropout")
        hidden = self.hidden_size

        def reorder(w: Tensor) -> Tensor:  # (..., 4H) i, j, f, o → i, f, j, o
            i, j, f, o = w.split(hidden, dim=-1)
            return torch.cat([i, f, j, o], dim=-1)

        bias = self.bias if self.bias is not None else x.new_zeros(4 * hidden)
        i, j, f, o = bias.split(hidden)
        b = torch.cat([i, f + self.forget_bias, j, o])
        params = [reorder(self.weight_ih).t(), reorder(self.weight_hh).t(), b, torch.zeros_like(b)]
        out, h, c = torch.lstm(
            x, (state.h.unsqueeze(0).contiguous(), state.c.unsqueeze(0).contiguous()),
            params, True, 1, 0.0, self.training, False, True,
        )
        return out, LSTMState(h[0], c[0])

    def zero_state(self, batch: int, device: torch.device | None = None) -> LSTMState:
        device = device or self.weight_hh.device
        zeros = torch.zeros(batch, self.hidden_size, device=device, dtype=self.weight_hh.dtype)
        return LSTMState(zeros, zeros.clone())
