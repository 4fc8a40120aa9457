"""The files shipped in the wheel: the default drawer and the recogniser load offline, know
the 24 classes of the teachers they were distilled from, and stay within their size budgets."""

from __future__ import annotations

import socket

import pytest
import torch

from vinci_cli.creativity import recogniser as recogniser_mod
from vinci_cli.creativity.recogniser import load_recogniser
from vinci_cli.model import store
from vinci_cli.model.classes import bind_class
from vinci_cli.model.sampling import sample

# The classes of ../shared/models/sketch-rnn-js (the teachers), written out so this test
# needs nothing outside the package.
TEACHER_CLASSES = (
    "ambulance", "antyoga", "bear", "bird", "bulldozer", "calendar", "diving_board", "dog",
    "dolphin", "hedgehog", "lantern", "lobster", "monkey", "mosquito", "parrot", "pool",
    "rabbit", "rain", "rhinoceros", "roller_coaster", "sheep", "toothbrush", "toothpaste",
    "trombone",
)


@pytest.fixture()
def no_network(monkeypatch: pytest.MonkeyPatch) -> None:
    """Any attempt to open a socket fails the test: the assets must load offline."""

    def refuse(*args: object, **kwargs: object) -> None:
        raise AssertionError("the embedded files tried to reach the network")

    monkeypatch.setattr(socket.socket, "connect", refuse)
    monkeypatch.setattr(socket, "create_connection", refuse)


def _asset_bytes(folder) -> int:
    return sum(p.stat().st_size for p in folder.iterdir() if p.is_file())


def test_default_drawer_is_the_class_model_within_5_mb(no_network: None) -> None:
    assert _asset_bytes(store.DEFAULT_DIR) <= 5 * 1024 * 1024
    model = store.load_model("default")
    assert model.config.classes == TEACHER_CLASSES
    assert model.config.conditional  # it has an encoder: the environment observes its z
    one = store.load_model("default:sheep")
    assert one.config.classes == ()
    # its latent bank (what a blank page decodes) covers every class, and so does one class's
    assert model.latents is not None
    assert sorted(set(model.latents.labels.tolist())) == list(range(len(TEACHER_CLASSES)))
    assert one.latents is not None and one.latents.labels is None


def test_default_drawer_draws_every_class_from_a_blank_page(no_network: None) -> None:
    model = store.load_model("default")
    labels = torch.arange(len(TEACHER_CLASSES))
    gen = torch.Generator().manual_seed(0)
    drawn = sample(model, len(TEACHER_CLASSES), temperature=0.5, generator=gen, labels=labels)
    for sketch in drawn:
        assert sketch.shape[0] >= 2 and (sketch[:, 2] == 0).any()  # some ink, pen down
    assert bind_class(model, "pool").config.classes == ()


def test_default_drawer_carries_a_guidance_weight_per_class(no_network: None) -> None:
    # vinci draw samples each class at the default's own weight (docs/pretrain.md, "A
    # weight per class"); the table must name every class once, with a weight >= 0, and
    # binding one class keeps that class's weight
    from vinci_cli.model.classes import CLASS_GUIDANCE, class_guidance

    model = store.load_model("default")
    table = model.metadata[CLASS_GUIDANCE]
    assert sorted(table) == sorted(TEACHER_CLASSES)
    weights = class_guidance(model, range(len(TEACHER_CLASSES)), -1.0)
    assert all(w >= 0 for w in weights) and len(set(weights)) > 1
    k = TEACHER_CLASSES.index("hedgehog")
    assert class_guidance(store.load_model("default:hedgehog"), [0], -1.0) == [weights[k]]


def test_embedded_recogniser_within_2_mb_knows_the_teacher_classes(no_network: None) -> None:
    assert _asset_bytes(recogniser_mod.ASSET_DIR) <= 2 * 1024 * 1024
    rec = load_recogniser()
    assert tuple(rec.classes) == TEACHER_CLASSES
