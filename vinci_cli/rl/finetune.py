"""Policy-gradient fine-tuning of a drawer on a reward, anchored to the drawer (experimental).

DDPG's actor is a deterministic stroke; a drawer is a *distribution* over strokes. Here the
drawer itself is the policy: drawings are sampled from it (at τ = 1, the model's own
density, or at the τ it is used at, whose tempered density is then the policy), each
finished drawing is scored by a reward plugin, and the decoder moves along REINFORCE's
gradient (Williams 1992) of the KL-regularised objective of RL
fine-tuning of generative models (Jaques et al. 2017; Ziegler et al. 2019):

    J(θ) = E_x~π_θ [ R(x) − β · (log π_θ(x) − log π_0(x)) ],
    ∇J ≈ mean_b [ (A_b − mean A) · ∇ log π_θ(x_b) ],  A_b = R(x_b) − β (log π_θ − log π_0)(x_b)

with ``π_0`` the frozen starting drawer and the batch mean as the baseline; optionally R
also pays for the rarity of the recognised class among the policy's recent drawings
(``diversity_weight``, :func:`class_rarity_bonus`). With ``candidates`` K > 1 the reward's
term is replaced by the likelihood of each start's best of K drawings (:func:`advantages`:
generate and test, distilled). Only the rows
the policy drew count (a seed is given, not drawn). ``vinci finetune`` runs it and writes
the fine-tuned drawer as a model folder; ``benchmarks/creativity_finetune.py`` is the
experiment (docs/creativity.md).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from torch import Tensor

from vinci_cli.errors import FieldError
from vinci_cli.model.classes import DEFAULT_GUIDANCE, choose_labels, class_guidance, has_classes
from vinci_cli.model.mixture import offset_log_density, temper
from vinci_cli.model.sampling import decoder_view, sample
from vinci_cli.model.sketch_rnn import SketchRNN
from vinci_cli.rewards.registry import load_reward
from vinci_cli.seeding import derive_seed, make_rng, torch_generator
from vinci_cli.sketch.shapes import seed_spec
from vinci_cli.sketch.strokes import normalise, stroke3_to_stroke5

LEARN = ("drawer", "ideas")
"""What ``vinci finetune`` can train (:attr:`FinetuneConfig.learn`)."""


@dataclass(frozen=True)
class FinetuneConfig:
    """Hyperparameters of :func:`finetune` (no paper default: the Vinci paper uses DDPG)."""

    reward: str = "creative"
    """The reward plugin scoring each finished drawing."""
    reward_options: dict[str, Any] = field(default_factory=dict)
    """Its options."""
    steps: int = 60
    """Policy-gradient updates (60 × 16 drawings: 6 minutes on this 2-core CPU, and what
    the experiment of docs/creativity.md used)."""
    batch: int = 16
    """Drawings per update (their mean reward is the REINFORCE baseline)."""
    learning_rate: float = 1e-4
    """Adam's rate on the drawer's weights; gradients are clipped to norm 1."""
    kl_weight: float = 0.1
    """β of the KL anchor to the starting drawer, per drawing."""
    max_len: int = 40
    """Most new rows per drawing (the battery gives the sampled drawer as many)."""
    seed_shapes: tuple[str, ...] = ("blank",)
    """Starts, round robin over the batch (``NAME``, ``NAME@SIZE`` or ``blank``)."""
    seed: int = 0
    """Seed of every draw."""
    eval_every: int = 0
    """Score the policy on ``eval_shapes`` before the first update and every this many
    updates, and return the best-scoring one (early stopping on held-out starts: a run
    that drifts keeps its best point); 0: return the last update's drawer."""
    eval_shapes: tuple[str, ...] = ()
    """Held-out starts of that evaluation (``vinci finetune --battery --eval-every N``
    trains on Form B's figures and evaluates on Form A's)."""
    eval_samples: int = 4
    """Drawings per evaluation start (the same noise at every evaluation)."""
    eval_temperature: float = 0.5
    """The temperature the evaluation samples at: the one the drawer is used at."""
    temperature: float = 1.0
    """τ the training drawings are sampled at; the policy trained is the drawer's density at
    τ (:func:`~vinci_cli.model.mixture.temper`), and the KL anchor compares the two drawers
    at τ. 1: the model's own density. The drawer is used at τ 0.5, where a change learnt at
    τ 1 shows only indirectly; training at 0.5 moves the distribution that is used."""
    diversity_weight: float = 0.0
    """w of the class-rarity bonus (:func:`class_rarity_bonus`): a drawing the reward's judge
    recognises also earns w times how rare its class is among the policy's recent recognised
    drawings. It pays for what the battery's flexibility and originality count: fine-tuned
    on ``creative`` alone, the drawer answered most items one way (docs/creativity.md).
    Needs a reward that reports ``last_label`` (the creativity rewards do). 0: off."""
    diversity_decay: float = 0.9
    """How much of the class counts each update keeps (0.9: about the last 10 updates)."""
    diversity_per_start: bool = False
    """Count the classes per start instead of over all the policy's drawings: a class is rare
    if it is rare among the recent drawings *from that figure*. The battery's originality
    and per-item flexibility are per item; counted over all drawings, an idea policy
    answered 23 of 44 items with the same class (docs/creativity.md)."""
    learn: str = "drawer"
    """What learns: ``drawer`` (its weights, the policy of the strokes) or ``ideas`` (its
    idea policy, which class it draws from each start, with the drawer frozen:
    :mod:`vinci_cli.rl.ideas`)."""
    ideas_learning_rate: float = 0.05
    """Adam's rate on the idea policy's class biases and fit-to-class map (``learn =
    "ideas"``): they are logits, where a step of 0.05 changes a class's odds by about 5 %."""
    fit_sharpness: float = 1.0
    """k of the idea policy's start and KL anchor ``π_0 = softmax(k·f)`` (``learn =
    "ideas"``; ``f`` the seed's per-step log-likelihood per class). At 1 the best-fitting
    class holds only 7–17 % of it on the battery's figures (near uniform), so a policy starts
    far from the drawer's own choice, the best fit; k 4 gives it 22–72 %, the same ranking."""
    guided: bool = False
    """Draw each class at the model's own class-guidance weight (``classes.class_guidance``,
    :data:`~vinci_cli.model.classes.DEFAULT_GUIDANCE` where it has none), as ``vinci draw``
    draws, in training and in the evaluation (``learn = "ideas"`` only: guided drawings
    are not samples of the drawer's own density, which ``learn = "drawer"`` trains). Off:
    plain sampling, as the runs before it."""
    candidates: int = 1
    """K > 1: *distil generate-and-test* instead of REINFORCE's centred reward. Each of the
    ``batch`` starts gets K candidate drawings; the one scoring best (reward plus the rarity
    bonus) is kept, if the judge recognised it, and the update maximises the kept drawings'
    likelihood (expert iteration, Anthony et al. 2017; reward-ranked fine-tuning, Dong et
    al. 2023) beside the same KL anchor over all K·batch drawings. It teaches the drawer
    what the ``bestK:`` subject picks (docs/creativity.md). 1: plain REINFORCE."""

    def __post_init__(self) -> None:
        for name in ("steps", "batch", "max_len", "eval_samples", "candidates"):
            if getattr(self, name) < 1:
                raise FieldError("finetune", name, f"must be >= 1, got {getattr(self, name)}")
        if self.eval_every < 0:
            raise FieldError("finetune", "eval_every", f"must be >= 0, got {self.eval_every}")
        if self.eval_every and not self.eval_shapes:
            raise FieldError("finetune", "eval_shapes", "an evaluation needs starts")
        for name in ("eval_temperature", "temperature"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise FieldError("finetune", name, "must be > 0")
        for spec in self.eval_shapes:
            seed_spec(spec)
        for name in ("learning_rate", "ideas_learning_rate", "fit_sharpness"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise FieldError("finetune", name, "must be > 0")
        if self.learn not in LEARN:
            raise FieldError("finetune", "learn", f"must be one of {', '.join(LEARN)}, got "
                             f"{self.learn!r}")
        if self.guided and self.learn != "ideas":
            raise FieldError("finetune", "guided", "guided drawings are not the drawer's own "
                             "density; guidance is for learn = ideas")
        if self.learn == "ideas" and self.candidates != 1:
            raise FieldError("finetune", "candidates", "best-of-K distils into the drawer; "
                             "with learn = ideas it must be 1")
        if not (math.isfinite(self.kl_weight) and self.kl_weight >= 0):
            raise FieldError("finetune", "kl_weight", "must be >= 0")
        if not (math.isfinite(self.diversity_weight) and self.diversity_weight >= 0):
            raise FieldError("finetune", "diversity_weight", "must be >= 0")
        if not 0 <= self.diversity_decay <= 1:
            raise FieldError("finetune", "diversity_decay", "must be in [0, 1]")
        for spec in self.seed_shapes:
            seed_spec(spec)


def class_rarity_bonus(labels: Sequence[str | None], counts: Mapping[str, float],
                       n_classes: int, decay: float) -> tuple[np.ndarray, dict[str, float]]:
    """Each drawing's class-rarity bonus in [−1, 1] and the updated class counts.

    The counts are decayed by ``decay`` and this batch's recognised labels added; with
    ``share_c`` a label's share of them and ``K = max(n_classes, 2)``, a recognised drawing
    earns ``clip(log(1 / (K·share_c)) / log K, −1, 1)``: 0 when every class is drawn
    equally often, +1 for a class with share ≤ 1/K², −1 when it is the only one drawn.
    An unrecognised drawing (label None) earns 0: the reward already gives it its worst.
    """
    new = {k: decay * v for k, v in counts.items()}
    for lab in labels:
        if lab is not None:
            new[lab] = new.get(lab, 0.0) + 1.0
    total = sum(new.values())
    k = max(n_classes, 2)
    out = np.zeros(len(labels))
    for i, lab in enumerate(labels):
        if lab is not None:
            out[i] = min(1.0, max(-1.0, math.log(total / (k * new[lab])) / math.log(k)))
    return out, new


def advantages(rewards: Tensor, kl: Tensor, kl_weight: float, candidates: int,
               recognised: Tensor) -> tuple[Tensor, Tensor]:
    """Each drawing's weight on ``∇ log π_θ(x)`` in the update, and which were kept.

    K = 1 (REINFORCE): ``A = R − β·kl`` centred on the batch mean. K > 1: the drawings are
    ``len / K`` groups of K consecutive candidates from one start; each group's best reward
    is kept if ``recognised`` (a group in which the reward's judge recognised nothing
    teaches nothing; a reward without a judge recognises every drawing) and weighs K, so
    that the mean over all drawings is the mean log-likelihood of the kept ones (maximum
    likelihood on the search's choices); the KL anchor's centred ``−β·kl`` applies to every
    drawing as in REINFORCE.
    """
    if candidates == 1:
        adv = rewards - kl_weight * kl
        return adv - adv.mean(), torch.ones(len(rewards), dtype=torch.bool)
    anchor = -kl_weight * kl
    best = rewards.reshape(-1, candidates).argmax(1)
    best = best + candidates * torch.arange(len(best))
    kept = torch.zeros(len(rewards), dtype=torch.bool)
    kept[best] = recognised[best]
    return candidates * kept.to(rewards.dtype) + anchor - anchor.mean(), kept


def scoped_rarity_bonus(labels: Sequence[str | None], scopes: Sequence[Any],
                        counts: Mapping[Any, Mapping[str, float]], n_classes: int,
                        decay: float) -> tuple[np.ndarray, dict[Any, dict[str, float]]]:
    """:func:`class_rarity_bonus` within each scope (drawing i's is ``scopes[i]``: one scope
    for all, or its start); ``counts`` per scope, a scope's decayed only when it recurs."""
    out = np.zeros(len(labels))
    new = {k: dict(v) for k, v in counts.items()}
    for scope in dict.fromkeys(scopes):
        idx = [i for i, sc in enumerate(scopes) if sc == scope]
        bonus, new[scope] = class_rarity_bonus([labels[i] for i in idx], counts.get(scope, {}),
                                               n_classes, decay)
        out[idx] = bonus
    return out, new


def drawn_log_prob(model: SketchRNN, views: list[np.ndarray], news: list[np.ndarray],
                   ended: list[bool], z: Tensor | None, labels: Tensor | None,
                   temperature: float = 1.0) -> Tensor:
    """``log π_τ(new rows | seed view)`` per drawing (normalised units; differentiable):
    the teacher-forced decoder over ``view ⊕ new ⊕ end``, offsets of the new rows and pen
    states of the new rows and of the end token when the drawing ended (Ha & Eck eq. 9's
    terms, as the model's own loss), under the distribution sampled at ``temperature``
    (:func:`~vinci_cli.model.mixture.temper`)."""
    s = model.config.scale_factor
    rows = []
    for v, n, e in zip(views, news, ended, strict=True):
        full = stroke3_to_stroke5(normalise(np.concatenate([v, n]), s), end=e)
        rows.append(full)
    longest = max(len(r) for r in rows)
    x5 = np.zeros((len(rows), longest, 5), dtype=np.float32)
    x5[:, :, 4] = 1.0
    off_mask = np.zeros((len(rows), longest), dtype=np.float32)
    pen_mask = np.zeros((len(rows), longest), dtype=np.float32)
    for b, (r, v, n, e) in enumerate(zip(rows, views, news, ended, strict=True)):
        x5[b, : len(r)] = r
        off_mask[b, len(v): len(v) + len(n)] = 1.0
        pen_mask[b, len(v): len(v) + len(n) + int(e)] = 1.0
    device = model.device
    x = torch.from_numpy(x5).to(device)
    start = torch.zeros(len(rows), 1, 5, device=device)
    start[:, :, 2] = 1.0
    out, _ = model.decode(torch.cat([start, x[:, :-1]], 1), model.condition(z, labels),
                          labels=labels)
    out = temper(out, model.config.num_mixture, temperature)
    log_off = offset_log_density(out, x[..., 0], x[..., 1], model.config.num_mixture)
    log_pen = torch.log_softmax(out[..., :3], -1).gather(-1, x[..., 2:5].argmax(-1, keepdim=True))
    return ((log_off * torch.from_numpy(off_mask).to(device)).sum(1)
            + (log_pen[..., 0] * torch.from_numpy(pen_mask).to(device)).sum(1))


def finetune(model: SketchRNN, config: FinetuneConfig,
             on_step: Callable[[int, dict[str, float]], None] | None = None) -> SketchRNN:
    """A copy of ``model`` fine-tuned by :data:`FinetuneConfig` (the model is not changed).
    ``learn = "ideas"`` is :func:`vinci_cli.rl.ideas.learn_ideas` (``vinci finetune`` picks)."""
    if config.learn != "drawer":
        raise FieldError("finetune", "learn", "finetune() trains the drawer; learn = ideas "
                         "is rl.ideas.learn_ideas")
    policy = copy.deepcopy(model).float()
    prior = copy.deepcopy(model).float().eval().requires_grad_(False)
    policy.eval()  # no dropout: the sampled density is the one trained
    opt = torch.optim.Adam([p for p in policy.parameters() if p.requires_grad],
                           lr=config.learning_rate)
    reward = load_reward(config.reward, config.reward_options)
    if config.diversity_weight and not reward.reports_labels:
        raise FieldError("finetune", "diversity_weight", f"reward {config.reward!r} does not "
                         "say which class it recognised (no last_label)")
    n_classes = len(policy.config.classes) if has_classes(policy) else 0
    counts: dict[Any, dict[str, float]] = {}
    seeds = [seed_spec(s) for s in config.seed_shapes]
    # a seed's class is fitted once, under the starting drawer (a blank page draws one)
    fitted = _fit(prior, seeds)
    cfg = policy.config
    held_out = [seed_spec(s) for s in config.eval_shapes] if config.eval_every else []
    held_fit = _fit(prior, held_out)
    best = (-math.inf, 0, None)  # (score, step, weights)
    if config.eval_every:
        best = (_evaluate(policy, reward, held_out, held_fit, config, n_classes), 0,
                copy.deepcopy(policy.state_dict()))
    for step in range(config.steps):
        gen = torch_generator(derive_seed(config.seed, step))
        rng = make_rng(derive_seed(config.seed, step, 1))
        k = config.candidates  # K consecutive drawings share a start (and a class)
        which = [(step * config.batch + b // k) % len(seeds) for b in range(config.batch * k)]
        starts = [seeds[i] for i in which]
        labels = _labels(policy, which, fitted, rng)
        z = None
        if cfg.conditional and policy.latents is not None:  # as sample() draws a blank page
            u = torch.rand(len(which), generator=gen, dtype=torch.float64)
            z = policy.latents.pick(u, None if labels is None else torch.tensor(labels))
        elif cfg.conditional:
            z = torch.randn(len(which), cfg.z_size, generator=gen)
        drawn = sample(policy, len(which), seed_strokes=starts, temperature=config.temperature,
                       max_len=config.max_len, z=None if z is None else z.numpy(),
                       labels=labels, generator=gen)
        news = [d[len(s):] for d, s in zip(drawn, starts, strict=True)]
        ended = [len(n) < config.max_len for n in news]
        scores, names = reward.score_each(drawn, [len(x) for x in starts])
        bonus, counts = scoped_rarity_bonus(names, _scopes(which, config), counts, n_classes,
                                            config.diversity_decay)
        views = [decoder_view(s) for s in starts]
        lab = None if labels is None else torch.tensor(labels)
        zt = None if z is None else z.to(policy.device)
        logp = drawn_log_prob(policy, views, news, ended, zt, lab, config.temperature)
        with torch.no_grad():
            logp0 = drawn_log_prob(prior, views, news, ended, zt, lab, config.temperature)
        r = torch.tensor(scores, dtype=torch.float32)
        r = r + config.diversity_weight * torch.from_numpy(bonus).float()
        adv, kept = advantages(r, (logp.detach() - logp0).cpu(), config.kl_weight, k,
                               torch.tensor([n is not None or not reward.reports_labels
                                             for n in names]))
        loss = -(adv.to(logp.device) * logp).mean()
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(policy.parameters(), 1.0)
        opt.step()
        stats = {"reward": float(np.mean(scores)), "kl": float((logp.detach() - logp0).mean()),
                 "recognised": float(np.mean([x > -1.0 for x in scores])),
                 "classes": float(len({n for n in names if n is not None})),
                 "rarity": float(bonus.mean())}
        if k > 1:
            stats["kept"] = float(kept.sum())
            stats["kept_reward"] = (float(np.mean(np.asarray(scores)[kept.numpy()]))
                                    if kept.any() else float("nan"))
        if config.eval_every and (step + 1) % config.eval_every == 0:
            stats["eval"] = _evaluate(policy, reward, held_out, held_fit, config, n_classes)
            if stats["eval"] > best[0]:
                best = (stats["eval"], step + 1, copy.deepcopy(policy.state_dict()))
        if on_step is not None:
            on_step(step + 1, stats)
    if config.eval_every:
        policy.load_state_dict(best[2])
        policy.metadata = {**policy.metadata, "finetune_selected": {
            "step": best[1], "eval_reward": round(best[0], 6)}}
    return policy


def _fit(prior: SketchRNN, seeds: list[np.ndarray]) -> list[int | None]:
    return [choose_labels(prior, s, 1, make_rng(0))[0] if has_classes(prior) and len(s)
            else None for s in seeds]


def _labels(policy: SketchRNN, which: list[int], fitted: list[int | None],
            rng: np.random.Generator) -> list[int] | None:
    """The class of each drawing: its seed's fitted class, a random one on a blank page."""
    if not has_classes(policy):
        return None
    n_cls = len(policy.config.classes)
    return [fitted[k] if fitted[k] is not None else int(rng.integers(n_cls)) for k in which]


@torch.no_grad()
def _evaluate(policy: SketchRNN, reward: Any, starts: list[np.ndarray],
              fitted: list[int | None], config: FinetuneConfig, n_classes: int,
              choose: Callable[[list[int], np.random.Generator], list[int] | None] | None = None,
              guide: SketchRNN | None = None) -> float:
    """Mean reward (with the class-rarity bonus among these drawings alone) of
    ``eval_samples`` drawings per held-out start at the evaluation temperature, drawn with
    the same noise every time (common random numbers, so two evaluations differ by the
    policy, not by luck). ``choose(which, rng)``: the drawings' classes (default: each
    start's fitted class, a random one on a blank page). ``guide``: draw each class at the
    model's own guidance weight against it (``FinetuneConfig.guided``)."""
    which = [k for k in range(len(starts)) for _ in range(config.eval_samples)]
    chosen = [starts[k] for k in which]
    rng = make_rng(derive_seed(config.seed, 7, 1))
    labels = (choose(which, rng) if choose is not None
              else _labels(policy, which, fitted, rng))
    drawn = sample(policy, len(which), seed_strokes=chosen, temperature=config.eval_temperature,
                   max_len=config.max_len, labels=labels,
                   generator=torch_generator(derive_seed(config.seed, 7)), guide=guide,
                   guidance=0.0 if guide is None else class_guidance(policy, labels,
                                                                      DEFAULT_GUIDANCE))
    scores, names = reward.score_each(drawn, [len(x) for x in chosen])
    bonus, _ = scoped_rarity_bonus(names, _scopes(which, config), {}, n_classes, 0.0)
    return float(np.mean(scores) + config.diversity_weight * bonus.mean())


def _scopes(which: list[int], config: FinetuneConfig) -> list[int | None]:
    """Each drawing's rarity scope: its start, or one for all (``diversity_per_start``)."""
    return list(which) if config.diversity_per_start else [None] * len(which)
