"""Learning the drawer's ideas: which class to draw from each start, on a reward.

``vinci finetune --learn ideas``. The drawer is frozen; what learns is its idea policy
``π(c | s)`` (:mod:`vinci_cli.model.ideas`: the fit prior ``softmax(f)`` plus learnt class
biases and a fit-to-class map). Each drawing's class is drawn from ``π``, the frozen drawer
draws it at τ, the reward scores it, and the policy follows REINFORCE's gradient of the
KL-regularised objective (Williams 1992; Jaques et al. 2017), now with an exact KL because
the action is one of C classes:

    J = E_s E_c~π(·|s) E_x~drawer(·|s, c) [R(x)] − β · E_s KL(π(·|s) ‖ π_0(·|s)),
    ∇J ≈ mean_b (R_b − baseline_{s_b}) ∇ log π(c_b | s_b) − β ∇ mean_b KL(π(·|s_b) ‖ π_0(·|s_b))

with a running mean reward per start as the baseline (starts differ in how much they pay)
and ``π_0`` the fit prior ``softmax(k·f)`` (``FinetuneConfig.fit_sharpness`` k), where the
policy also starts. It is a contextual bandit over ideas: the agent learns what the
drawer can draw recognisably, and differently, from each figure; its drawings are always
the drawer's own (a drawing's log-likelihood under the drawer given its class is unchanged).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from typing import Any

import numpy as np
import torch

from vinci_cli.errors import FieldError
from vinci_cli.model.classes import (
    DEFAULT_GUIDANCE,
    bind_mean_class,
    class_fits,
    class_guidance,
    has_classes,
)
from vinci_cli.model.ideas import IdeaPolicy, idea_logits, sample_ideas
from vinci_cli.model.sampling import sample
from vinci_cli.model.sketch_rnn import SketchRNN
from vinci_cli.rewards.registry import load_reward
from vinci_cli.rl.finetune import FinetuneConfig, _evaluate, _scopes, scoped_rarity_bonus
from vinci_cli.seeding import derive_seed, make_rng, torch_generator
from vinci_cli.sketch.shapes import seed_spec

BASELINE_DECAY = 0.9
"""How much of a start's running mean reward each update keeps (its REINFORCE baseline)."""


def learn_ideas(model: SketchRNN, config: FinetuneConfig,
                on_step: Callable[[int, dict[str, float]], None] | None = None) -> SketchRNN:
    """A copy of ``model`` whose idea policy is trained by :data:`FinetuneConfig` (``steps``
    updates of ``batch`` drawings, ``ideas_learning_rate``, ``kl_weight`` β, ``temperature``
    of the drawings); the drawer's weights are the model's."""
    if not has_classes(model):
        raise FieldError("finetune", "learn", "ideas are classes: the model has none")
    out = copy.deepcopy(model).float().eval()
    drawer = out  # frozen: only its idea policy is replaced
    start = out.ideas or IdeaPolicy.fit_prior(len(out.config.classes), config.fit_sharpness)
    bias = torch.tensor(start.bias, dtype=torch.float64, requires_grad=True)
    weight = torch.tensor(start.weight, dtype=torch.float64, requires_grad=True)
    opt = torch.optim.Adam([bias, weight], lr=config.ideas_learning_rate)
    reward = load_reward(config.reward, config.reward_options)
    if config.diversity_weight and not reward.reports_labels:
        raise FieldError("finetune", "diversity_weight", f"reward {config.reward!r} does not "
                         "say which class it recognised (no last_label)")
    n_classes = len(out.config.classes)
    seeds = [seed_spec(s) for s in config.seed_shapes]
    fits = torch.from_numpy(class_fits(drawer, seeds))
    prior = torch.log_softmax(config.fit_sharpness * fits, -1)  # π_0 = softmax(k·f)
    held_out = [seed_spec(s) for s in config.eval_shapes] if config.eval_every else []
    held_fits = class_fits(drawer, held_out) if held_out else np.zeros((0, n_classes))
    # guided: every class at the drawer's own weight against its mean-class decoder
    guide = bind_mean_class(drawer) if config.guided else None

    def weights(labels: list[int]) -> float | list[float]:
        return 0.0 if guide is None else class_guidance(drawer, labels, DEFAULT_GUIDANCE)

    def current() -> IdeaPolicy:
        return IdeaPolicy(bias.detach().float().numpy().copy(),
                          weight.detach().float().numpy().copy())

    def evaluate() -> float:
        policy = current()
        return _evaluate(drawer, reward, held_out, [None] * len(held_out), config, n_classes,
                         lambda which, rng: sample_ideas(policy, held_fits[which],
                                                         rng.random(len(which))),
                         guide)

    best = (-math.inf, 0, current())
    if config.eval_every:
        best = (evaluate(), 0, current())
    baseline: dict[int, float] = {}
    counts: dict[Any, dict[str, float]] = {}
    for step in range(config.steps):
        gen = torch_generator(derive_seed(config.seed, step))
        rng = make_rng(derive_seed(config.seed, step, 1))
        which = [(step * config.batch + b) % len(seeds) for b in range(config.batch)]
        logits = idea_logits(fits[which], bias, weight)
        labels = sample_ideas(current(), fits[which].numpy(), rng.random(len(which)))
        z = None
        if drawer.config.conditional and drawer.latents is not None:
            u = torch.rand(len(which), generator=gen, dtype=torch.float64)
            z = drawer.latents.pick(u, torch.tensor(labels)).numpy()
        drawn = sample(drawer, len(which), seed_strokes=[seeds[i] for i in which],
                       temperature=config.temperature, max_len=config.max_len, z=z,
                       labels=labels, generator=gen, guide=guide, guidance=weights(labels))
        scores, names = reward.score_each(drawn, [len(seeds[i]) for i in which])
        bonus, counts = scoped_rarity_bonus(names, _scopes(which, config), counts, n_classes,
                                            config.diversity_decay)
        r = np.asarray(scores) + config.diversity_weight * bonus
        # each start's mean reward in this batch: the baseline of a start seen first now
        means = {i: float(np.mean(r[np.array(which) == i])) for i in set(which)}
        adv = np.array([r[b] - baseline.get(i, means[i]) for b, i in enumerate(which)])
        for i, mean_i in means.items():
            baseline[i] = (BASELINE_DECAY * baseline[i] + (1 - BASELINE_DECAY) * mean_i
                           if i in baseline else mean_i)
        log_pi = torch.log_softmax(logits, -1)
        chosen = log_pi[torch.arange(len(which)), torch.tensor(labels)]
        kl = (log_pi.exp() * (log_pi - prior[which])).sum(-1)
        loss = -(torch.from_numpy(adv) * chosen).mean() + config.kl_weight * kl.mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        p = log_pi.detach().exp()
        stats = {"reward": float(np.mean(scores)), "kl": float(kl.detach().mean()),
                 "recognised": float(np.mean([x > -1.0 for x in scores])),
                 "classes": float(len({n for n in names if n is not None})),
                 "rarity": float(bonus.mean()),
                 "entropy": float(-(p * log_pi.detach()).sum(-1).mean())}
        if config.eval_every and (step + 1) % config.eval_every == 0:
            stats["eval"] = evaluate()
            if stats["eval"] > best[0]:
                best = (stats["eval"], step + 1, current())
        if on_step is not None:
            on_step(step + 1, stats)
    out.ideas = best[2] if config.eval_every else current()
    if config.eval_every:
        out.metadata = {**out.metadata, "finetune_selected": {
            "step": best[1], "eval_reward": round(best[0], 6)}}
    return out
