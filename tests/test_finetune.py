"""REINFORCE fine-tuning of the drawer (vinci_cli/rl/finetune.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from vinci_cli.errors import FieldError
from vinci_cli.model.sampling import sample
from vinci_cli.model.scoring import sketch_nll
from vinci_cli.model.store import load_model
from vinci_cli.rl.finetune import FinetuneConfig, drawn_log_prob, finetune
from vinci_cli.seeding import torch_generator


@pytest.fixture(scope="module")
def drawer():
    return load_model("default")


def test_log_prob_of_a_drawing_is_vinci_scores_likelihood(drawer):
    k = drawer.label_index("rain")
    s = sample(drawer, 1, labels=k, temperature=0.5, max_len=30, generator=torch_generator(1))[0]
    empty = np.zeros((0, 3), np.float32)
    z = torch.zeros(1, drawer.config.z_size)
    got = float(drawn_log_prob(drawer, [empty], [s], [True], z, torch.tensor([k])).detach())
    # vinci score: per-step NLL in pixels over n rows + the end token; offsets in pixels
    n = len(s)
    nll = float(sketch_nll([load_model("default:rain")], [s])[0, 0]) * (n + 1)
    want = -nll + 2 * n * math.log(drawer.config.scale_factor)
    assert got == pytest.approx(want, rel=1e-4)


def test_seed_rows_do_not_count(drawer):
    k = drawer.label_index("pool")
    s = sample(drawer, 1, labels=k, temperature=0.5, max_len=20, generator=torch_generator(2))[0]
    z = torch.zeros(1, drawer.config.z_size)
    lab = torch.tensor([k])
    whole = float(drawn_log_prob(drawer, [s[:0]], [s], [True], z, lab).detach())
    head = float(drawn_log_prob(drawer, [s[:0]], [s[:5]], [False], z, lab).detach())
    tail = float(drawn_log_prob(drawer, [s[:5]], [s[5:]], [True], z, lab).detach())
    assert whole == pytest.approx(head + tail, rel=1e-4)


def test_finetune_moves_the_weights_repeatably(drawer):
    cfg = FinetuneConfig(reward="black-pixels", steps=2, batch=4, max_len=8,
                         seed_shapes=("blank", "circle"), learning_rate=1e-3)
    a = finetune(drawer, cfg)
    b = finetune(drawer, cfg)
    w0 = drawer.decoder.output.weight.float()
    assert not torch.equal(a.decoder.output.weight, w0)  # it learnt something
    assert torch.equal(a.decoder.output.weight, b.decoder.output.weight)  # seeded
    assert torch.equal(drawer.decoder.output.weight.float(), w0)  # the input is untouched


@pytest.mark.parametrize("field,value", [("steps", 0), ("kl_weight", -1.0),
                                         ("learning_rate", 0.0)])
def test_bad_settings_name_the_field(field, value):
    with pytest.raises(FieldError, match=field):
        FinetuneConfig(**{field: value})
