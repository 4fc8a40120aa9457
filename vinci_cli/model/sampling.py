"""Drawing sketches from a Sketch-RNN decoder (Ha & Eck 2017, §3.2 and eq. 8).

Each step's stroke-5 row is drawn from the decoder's mixture (:mod:`vinci_cli.model.mixture`)
under a temperature τ, following sketch-rnn-js: σ scaled by √τ, π and pen softmax at
``0.5 + 0.5τ``. All noise of sketch ``b`` is one row of a uniform block drawn from a CPU
generator, so a batch position repeats exactly whatever the batch size or the device.
Inputs and outputs are stroke-3 in pixels; the model runs in normalised units.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from torch import Tensor

from vinci_cli.model.mixture import guide_logits, split_output
from vinci_cli.model.sketch_rnn import SketchRNN
from vinci_cli.sketch.strokes import (
    as_stroke3,
    check_finite,
    normalise,
    simplify,
    stroke3_to_stroke5,
)

SEED_EPSILON = 2.0
"""Pixels of Ramer–Douglas–Peucker tolerance applied to a seed before the decoder reads it:
Quick, Draw!'s own simplification (its drawings, and so the teachers' and the default
drawer's training data, have rows of ~30 px). A seed figure of densely sampled points (the
battery's 49-row egg) otherwise looks to the decoder like a long finished drawing, and it
ends at once: 9 of 44 of the default drawer's τ 0.5 continuations of the battery's figures
added nothing, 0 of 44 once the seed is simplified (benchmarks/drawer_sampling.py). The
pen ends where the seed ends either way (RDP keeps every stroke's end points); the returned
sketch keeps the seed as drawn."""


def decoder_view(seed: np.ndarray, epsilon: float = SEED_EPSILON) -> np.ndarray:
    """The seed as the decoder reads it (see :data:`SEED_EPSILON`); 0 keeps it as is."""
    return simplify(seed, epsilon) if epsilon > 0 and len(seed) > 2 else seed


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
    labels: Any = None,
    generator: torch.Generator | None = None,
    seed_epsilon: float = SEED_EPSILON,
    guide: SketchRNN | None = None,
    guidance: float | Sequence[float] = 0.0,
) -> list[np.ndarray]:
    """Draw ``n`` sketches at once (one decoder step for the whole batch per time step).

    ``seed_strokes``: stroke-3 in pixels (one array for all, or a list of ``n``): it is fed
    through the decoder (continuation) and each returned sketch starts with its seed rows,
    followed by at most ``max_len`` new rows (default ``config.max_seq_len``); each sketch
    stops at its own end token (not included). ``temperature`` τ follows sketch-rnn-js
    (σ·√τ, softmax of π and pen at 0.5 + 0.5τ); ``greedy`` takes modes instead.
    Conditional models use ``z`` (``(z_size,)`` or ``(n, z_size)``), else a code of the
    sketch's class from the model's latent bank (:mod:`vinci_cli.model.latents`), else a
    prior draw;
    class-conditional ones need ``labels``, one class index per sketch (or one for all).
    ``generator`` is a CPU ``torch.Generator``: all noise of sketch ``b`` is drawn as row
    ``b`` of one uniform block, so sketch 0 of a batch equals a batch of one with the same
    seed, on any device. The decoder reads each seed RDP-simplified by ``seed_epsilon``
    pixels (:data:`SEED_EPSILON`; 0: as drawn). ``guide``, a model of the same shape given
    no class (``classes.bind_mean_class`` of the class model), is stepped beside ``model``
    on the same rows and the same z, and each step's pen and π logits are pushed away
    from its own by ``guidance`` w (:func:`~vinci_cli.model.mixture.guide_logits`; one w
    for all, or one a sketch, e.g. each class's own; w = 0 or no guide: plain sampling).
    Returns float32 stroke-3 arrays in pixels.
    """
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    if not greedy and not (math.isfinite(temperature) and temperature > 0):
        raise ValueError(f"temperature must be > 0, got {temperature}")
    cfg = model.config
    max_len = cfg.max_seq_len if max_len is None else int(max_len)
    if max_len < 1:
        raise ValueError(f"max_len must be >= 1, got {max_len}")
    if guide is not None:
        g = guide.config
        if g.classes or (g.z_size, g.num_mixture) != (cfg.z_size, cfg.num_mixture) \
                or g.conditional != cfg.conditional:
            raise ValueError("the guide must be a model without classes of the same z size "
                             "and mixtures as the model (classes.bind_mean_class)")
        if guide.device != model.device:
            raise ValueError(f"the guide is on {guide.device}, the model on {model.device}")
    w_rows = np.broadcast_to(np.asarray(guidance, dtype=np.float64), (n,))
    if not (np.isfinite(w_rows).all() and (w_rows >= 0).all()):
        raise ValueError(f"guidance must be >= 0, got {guidance}")
    if not w_rows.any():
        guide = None  # plain sampling: no second decoder to step
    w_step: float | Tensor = float(w_rows[0]) if (w_rows == w_rows[0]).all() else \
        torch.tensor(w_rows, dtype=torch.float32, device=model.device)[:, None]
    seeds = _as_seed_list(seed_strokes, n)
    views = [decoder_view(sd, seed_epsilon) for sd in seeds]
    device = model.device
    if generator is None:
        generator = torch.Generator()
        generator.seed()
    z_noise = 2 * cfg.z_size if cfg.conditional and z is None else 0
    noise = torch.rand(n, 4 * max_len + z_noise, generator=generator, dtype=torch.float64)
    noise = noise.to(device=device, dtype=torch.float32)

    lab: Tensor | None = None
    if cfg.classes:
        if labels is None:
            raise ValueError("a class-conditional model needs a class per sketch (labels)")
        lab = torch.as_tensor(np.broadcast_to(np.asarray(labels, dtype=np.int64), (n,)).copy())
        if lab.min() < 0 or lab.max() >= len(cfg.classes):
            raise ValueError(f"labels must be class indices in 0..{len(cfg.classes) - 1}")
    elif labels is not None:
        raise ValueError("this model has no classes; labels are not used")

    zt: Tensor | None = None
    if cfg.conditional:
        if z is None and model.latents is not None:
            # Ex-post density estimation (model/latents.py): a posterior mean of the class.
            zt = model.latents.pick(noise[:, 4 * max_len], lab).to(device)
        elif z is None:
            zt = _box_muller(
                noise[:, 4 * max_len : 4 * max_len + cfg.z_size], noise[:, -cfg.z_size :]
            )[0]
        else:
            zt = torch.as_tensor(np.asarray(z, dtype=np.float32), device=device)
            if zt.dim() == 1:
                zt = zt.expand(n, -1)
            if tuple(zt.shape) != (n, cfg.z_size):
                raise ValueError(f"z must have shape ({cfg.z_size},) or ({n}, {cfg.z_size})")
    lab_dev = None if lab is None else lab.to(device)
    z_free = zt  # the guide's conditioning: z alone
    if lab_dev is not None:
        zt = model.condition(zt, lab_dev)
    step_noise = noise[:, : 4 * max_len].view(n, max_len, 4)

    seed_len = torch.tensor([len(s) for s in views], device=device)
    longest = int(seed_len.max())
    seed5 = torch.zeros(n, max(longest, 1), 5, device=device)
    for b, s in enumerate(views):
        if len(s):
            seed5[b, : len(s)] = torch.from_numpy(
                stroke3_to_stroke5(normalise(s, cfg.scale_factor), end=False)
            )

    was_training = model.training
    model.eval()
    guide_training = guide is not None and guide.training
    if guide is not None:
        guide.eval()
    try:
        state = model.initial_state(zt, n)
        free_state = None if guide is None else guide.initial_state(z_free, n)
        x = torch.zeros(n, 5, device=device)
        x[:, 2] = 1.0
        done = torch.zeros(n, dtype=torch.bool, device=device)
        count = torch.zeros(n, dtype=torch.long, device=device)
        rows = torch.arange(n, device=device)
        drawn: list[Tensor] = []
        keep: list[Tensor] = []
        for t in range(longest + max_len):
            y, state = model.step_raw(x, state, zt, labels=lab_dev)
            if guide is not None:
                y_free, free_state = guide.step_raw(x, free_state, z_free)
                y = guide_logits(y, y_free, cfg.num_mixture, w_step)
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
        if guide is not None:
            guide.train(guide_training)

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


