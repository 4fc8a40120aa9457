"""The raster recogniser: rasters, files, calibration, training, `vinci classify`."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import SHARED
from safetensors.torch import load_file, save_file
from typer.testing import CliRunner

from vinci_cli.cli import app
from vinci_cli.creativity import recogniser as rmod
from vinci_cli.creativity import recogniser_augment as ra
from vinci_cli.creativity import recogniser_train as rt
from vinci_cli.creativity.recogniser import (
    NONE,
    NetConfig,
    Recogniser,
    RecogniserNet,
    init_weights,
    load_recogniser,
)
from vinci_cli.errors import DataFormatError, InputError, ModelFormatError, ModelNotFoundError
from vinci_cli.seeding import make_rng, torch_generator
from vinci_cli.sketch.labelled import LabelledSet, LabelledSplit, save_labelled
from vinci_cli.sketch.strokes import polylines_to_stroke3, quickdraw_style, smooth_polyline
from vinci_cli.sketch.thumbnail import RasterSpec, rasterise

TINY_NET = NetConfig(size=32, channels=(4, 4, 8, 8), hidden=8)
CLASSES = ("circle", "line", "square")


def _tiny(seed: int = 0) -> Recogniser:
    net = RecogniserNet(TINY_NET, len(CLASSES) + 1)
    init_weights(net, torch_generator(seed))
    return Recogniser(net, CLASSES, temperature=1.5, threshold=0.4, metadata={"note": "test"})


@pytest.fixture
def tiny_dir(tmp_path: Path) -> Path:
    return _tiny().save(tmp_path / "rec")


def _rect(w: float, h: float, x0: float = 10.0, y0: float = 20.0) -> np.ndarray:
    pts = np.array([[x0, y0], [x0 + w, y0], [x0 + w, y0 + h], [x0, y0 + h], [x0, y0]])
    return polylines_to_stroke3([pts])


def _ink_box(img: np.ndarray) -> tuple[int, int, int, int]:
    ys, xs = np.nonzero(img > 0.05)
    return int(xs.min()), int(ys.min()), int(xs.max()), int(ys.max())


# ----------------------------------------------------------------------------- rasters


def test_raster_fits_the_box_keeps_aspect_and_repeats() -> None:
    spec = RasterSpec(size=64, margin=4, line_width=2)
    img = rasterise(_rect(200, 100), spec)
    assert img.shape == (64, 64) and img.dtype == np.float32
    assert 0 <= img.min() and img.max() <= 1 and img.sum() > 0
    x0, y0, x1, y1 = _ink_box(img)
    w, h = x1 - x0, y1 - y0
    assert 54 <= w <= 59  # the long side spans size - 2 margin (+ the line width)
    assert abs(w / h - 2.0) < 0.2  # aspect kept
    assert abs((x0 + x1) / 2 - 31.5) <= 1 and abs((y0 + y1) / 2 - 31.5) <= 1  # centred
    assert np.array_equal(img, rasterise(_rect(200, 100), spec))  # deterministic
    # scale and position of the input do not matter
    assert np.abs(img - rasterise(_rect(20, 10, -500, 3), spec)).mean() < 0.01


def test_raster_of_a_dot_and_of_nothing() -> None:
    dot = rasterise(np.array([[5.0, 5.0, 1.0]], np.float32))
    assert dot.sum() > 0 and dot[30:34, 30:34].max() > 0
    assert rasterise(np.zeros((0, 3), np.float32)).sum() == 0


def test_quickdraw_style_raster_matches_the_converted_sketch() -> None:
    rng = make_rng(3)
    raw = polylines_to_stroke3([np.cumsum(rng.normal(0, 9, (80, 2)), axis=0) + 400,
                                np.cumsum(rng.normal(0, 9, (40, 2)), axis=0)])
    styled = RasterSpec(size=64, style="quickdraw")
    img = rasterise(raw, styled)
    assert np.array_equal(img, rasterise(quickdraw_style(raw), RasterSpec(size=64)))
    assert not np.array_equal(img, rasterise(raw, RasterSpec(size=64)))  # RDP changed it
    with pytest.raises(ValueError, match="style"):
        RasterSpec(style="fancy")
    with pytest.raises(InputError, match="style"):
        NetConfig(style="fancy")


# ----------------------------------------------------------------------------- files


def test_style_is_saved_and_old_configs_read_as_none(tmp_path: Path, tiny_dir: Path) -> None:
    net = RecogniserNet(NetConfig(**{**TINY_NET.__dict__, "style": "quickdraw"}), 4)
    init_weights(net, torch_generator(0))
    rec = Recogniser.load(Recogniser(net, CLASSES).save(tmp_path / "styled"))
    assert rec.config.style == "quickdraw" and rec.config.raster.style == "quickdraw"
    cfg_path = tiny_dir / "config.json"
    cfg = json.loads(cfg_path.read_text())
    del cfg["network"]["style"]  # a config written before the field
    cfg_path.write_text(json.dumps(cfg))
    assert Recogniser.load(tiny_dir).config.style == "none"


def test_save_load_round_trip(tiny_dir: Path) -> None:
    rec = Recogniser.load(tiny_dir)
    assert rec.classes == CLASSES and rec.temperature == 1.5 and rec.threshold == 0.4
    assert rec.metadata["note"] == "test"
    cfg = json.loads((tiny_dir / "config.json").read_text())
    assert cfg["format"] == "vinci-recogniser" and cfg["format_version"] == 1
    sketches = [_rect(30, 10), _rect(5, 40)]
    again = Recogniser.load(rec.save(tiny_dir.parent / "again"))
    assert np.array_equal(rec.logits(sketches), again.logits(sketches))
    fresh = _tiny()
    assert np.allclose(fresh.logits(sketches), rec.logits(sketches), atol=0.05)  # float16


def test_bad_recogniser_folders_are_typed_errors(tiny_dir: Path, tmp_path: Path) -> None:
    with pytest.raises(ModelNotFoundError, match="no such recogniser"):
        Recogniser.load(tmp_path / "nope")
    cfg, weights = tiny_dir / "config.json", tiny_dir / "model.safetensors"
    good_cfg, good_w = cfg.read_text(), weights.read_bytes()

    cfg.write_text("{not json")
    with pytest.raises(ModelFormatError, match=r"config\.json"):
        Recogniser.load(tiny_dir)
    cfg.write_text(json.dumps({**json.loads(good_cfg), "format_version": 99}))
    with pytest.raises(ModelFormatError, match="format_version"):
        Recogniser.load(tiny_dir)
    cfg.write_text(json.dumps({**json.loads(good_cfg), "classes": ["a", "b"]}))
    with pytest.raises(ModelFormatError, match="shape"):
        Recogniser.load(tiny_dir)
    cfg.write_text(good_cfg)

    weights.write_bytes(good_w[: len(good_w) // 2])
    with pytest.raises(ModelFormatError, match=r"model\.safetensors"):
        Recogniser.load(tiny_dir)
    weights.write_bytes(good_w)
    state = load_file(str(weights))
    state["out.bias"] = torch.full_like(state["out.bias"], float("nan"))
    save_file(state, str(weights))
    with pytest.raises(ModelFormatError, match="NaN"):
        Recogniser.load(tiny_dir)
    weights.unlink()
    with pytest.raises(ModelNotFoundError, match=r"model\.safetensors"):
        Recogniser.load(tiny_dir)


def test_probabilities_sum_to_one_and_verdicts_follow_them() -> None:
    rec = _tiny()
    sketches = [_rect(30, 10), _rect(5, 40), np.array([[0, 0, 1.0]], np.float32)]
    probs = rec.probabilities(sketches)
    assert probs.shape == (3, 4) and np.allclose(probs.sum(axis=1), 1.0)
    for v, row in zip(rec.classify(sketches, top=4), probs, strict=True):
        assert v.p == pytest.approx(row.max()) and v.label == rec.labels[int(row.argmax())]
        assert v.recognized == (v.label != NONE and v.p >= rec.threshold)
        assert [c for c, _ in v.top] == [rec.labels[int(j)] for j in np.argsort(-row)]
    with pytest.raises(InputError, match="--top"):
        rec.classify(sketches, top=0)


def test_temperature_scaling_lowers_validation_nll() -> None:
    rng = make_rng(0)
    labels = rng.integers(0, 5, 400)
    logits = rng.normal(0, 1, (400, 5))
    logits[np.arange(400), labels] += 2.0
    logits *= 4.0  # overconfident
    t = rt.fit_temperature(logits, labels)
    assert t > 1.5
    assert rt.nll(logits, labels, t) < rt.nll(logits, labels, 1.0) - 0.1


def test_threshold_rule() -> None:
    # two positives (class 0 p 0.9, class 1 p 0.6), two negatives called class 0 at 0.5, 0.7
    probs = np.array([[0.9, 0.05, 0.05], [0.2, 0.6, 0.2], [0.5, 0.2, 0.3], [0.7, 0.1, 0.2]])
    labels = np.array([0, 1, 2, 2])
    t = rt.choose_threshold(probs, labels, labels == 2, none_index=2)
    assert t == pytest.approx(0.51)  # both positives kept, one negative rejected


# ----------------------------------------------------------------------------- embedded


def test_embedded_recogniser_calls_scribbles_none() -> None:
    if not (rmod.ASSET_DIR / rmod.WEIGHTS_FILE).is_file():
        pytest.skip("no embedded recogniser installed in this checkout")
    rec = load_recogniser()
    assert len(rec.classes) == 24 and len(rec.metadata["held_out_negatives"]) == 60
    rng = make_rng(1234)
    sketches = [polylines_to_stroke3(ra.scribble(rng)) for _ in range(20)]
    verdicts = rec.classify(sketches)
    assert sum(not v.recognized for v in verdicts) >= 15


def test_no_recogniser_installed_is_exit_1(monkeypatch: pytest.MonkeyPatch, tmp_path: Path,
                                          runner: CliRunner) -> None:
    monkeypatch.setattr(rmod, "ASSET_DIR", tmp_path / "empty")
    sketch = tmp_path / "s.json"
    sketch.write_text(json.dumps({"strokes": _rect(10, 10).tolist()}))
    result = runner.invoke(app, ["classify", str(sketch)])
    assert result.exit_code == 1
    assert "no recogniser is installed" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


# ----------------------------------------------------------------------------- CLI


def _files(tmp_path: Path) -> dict[str, Path]:
    js = tmp_path / "two.json"
    js.write_text(json.dumps([{"strokes": _rect(30, 10).tolist()},
                              {"strokes": _rect(10, 30).tolist()}]))
    nd = tmp_path / "one.ndjson"
    nd.write_text(json.dumps({"word": "square", "drawing": [[[0, 50, 50, 0, 0],
                                                            [0, 0, 50, 50, 0]]]}) + "\n")
    svg = tmp_path / "one.svg"
    svg.write_text('<svg xmlns="http://www.w3.org/2000/svg" width="100" height="100">'
                   '<polyline points="10,10 90,10 90,90" /></svg>')
    return {"json": js, "ndjson": nd, "svg": svg}


def test_classify_json_ndjson_svg(tmp_path: Path, tiny_dir: Path, runner: CliRunner) -> None:
    f = _files(tmp_path)
    result = runner.invoke(app, ["classify", str(f["json"]), str(f["ndjson"]), str(f["svg"]),
                                 "--json", "--top", "2", "--recogniser", str(tiny_dir),
                                 "--device", "cpu"])
    assert result.exit_code == 0, result.output
    docs = [json.loads(line) for line in result.stdout.splitlines()]
    assert [(Path(d["file"]).name, d["index"]) for d in docs] == [
        ("two.json", 0), ("two.json", 1), ("one.ndjson", 0), ("one.svg", 0)]
    for d in docs:
        assert set(d) == {"file", "index", "class", "p", "recognized", "top"}
        assert d["class"] in (*CLASSES, NONE) and len(d["top"]) == 2
        assert d["top"][0] == [d["class"], d["p"]]
    table = runner.invoke(app, ["classify", str(f["svg"]), "--recogniser", str(tiny_dir)])
    assert table.exit_code == 0 and "one.svg #0:" in table.stdout


@pytest.mark.parametrize("case", ["missing", "unknown-suffix", "bad-json", "top0", "bad-rec"])
def test_classify_bad_input_is_one_line_exit_2(case: str, tmp_path: Path, tiny_dir: Path,
                                               runner: CliRunner) -> None:
    f = _files(tmp_path)
    args = {"missing": [str(tmp_path / "nope.json")],
            "unknown-suffix": [str(tmp_path / "x.png")],
            "bad-json": [str(tmp_path / "bad.json")],
            "top0": [str(f["json"]), "--top", "0"],
            "bad-rec": [str(f["json"])]}[case]
    (tmp_path / "x.png").write_bytes(b"\x89PNG")
    (tmp_path / "bad.json").write_text("[{")
    rec = str(tmp_path / "norec") if case == "bad-rec" else str(tiny_dir)
    result = runner.invoke(app, ["classify", *args, "--recogniser", rec])
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in result.output
    want = {"missing": "nope.json", "unknown-suffix": "x.png", "bad-json": "bad.json",
            "top0": "--top", "bad-rec": "norec"}[case]
    assert want in lines[0]


@pytest.mark.skipif(not (SHARED / "models" / "sketch-rnn-js").is_dir(),
                    reason=f"needs the shared Sketch-RNN models at {SHARED} (absent here)")
def test_classify_with_the_bank(tmp_path: Path, tiny_dir: Path, runner: CliRunner) -> None:
    bank = tmp_path / "bank"
    bank.mkdir()
    for name in ("bear", "pool"):
        (bank / f"{name}.gen.json").symlink_to(SHARED / "models" / "sketch-rnn-js"
                                               / f"{name}.gen.json")
    f = _files(tmp_path)
    result = runner.invoke(app, ["classify", str(f["ndjson"]), "--json", "--recogniser",
                                 str(tiny_dir), "--bank", str(bank)])
    assert result.exit_code == 0, result.output
    doc = json.loads(result.stdout)
    assert doc["bank"]["class"] in ("bear", "pool") and 0 <= doc["bank"]["p"] <= 1


# ----------------------------------------------------------------------------- training


def _toy_data(tmp_path: Path) -> tuple[LabelledSet, rt.Negatives]:
    rng = make_rng(7)

    def shape(c: int) -> np.ndarray:
        t = np.linspace(0, 2 * np.pi, 12)
        if c == 0:
            pts = np.column_stack([np.cos(t), np.sin(t)]) * 50 + rng.normal(0, 2, (12, 2))
        elif c == 1:
            pts = np.array([[0, 0], [100, rng.uniform(-10, 10)]])
        else:
            pts = np.array([[0, 0], [60, 0], [60, 60], [0, 60], [0, 0]]) + rng.normal(0, 2, 2)
        return polylines_to_stroke3([pts])

    def split(n: int) -> LabelledSplit:
        labels = np.arange(n) % 3
        return LabelledSplit([shape(int(c)) for c in labels], labels.astype(np.int64))

    data = LabelledSet(CLASSES, split(24), split(9), split(0))
    neg_dir = tmp_path / "qd"
    neg_dir.mkdir()
    for k in range(5):
        lines = [json.dumps({"word": f"neg{k}", "drawing": [
            [[int(v) for v in rng.integers(0, 255, 4)], [int(v) for v in rng.integers(0, 255, 4)]]
        ]}) for _ in range(3)]
        (neg_dir / f"neg {k}.ndjson").write_text("\n".join(lines) + "\n")
    (neg_dir / "circle.ndjson").write_text((neg_dir / "neg 0.ndjson").read_text())  # a class
    config = _toy_config()
    neg = rt.load_negatives(neg_dir, CLASSES, config)
    assert "circle" not in neg.split.train + neg.split.valid + neg.split.held_out
    assert len(neg.split.held_out) == 2 and len(neg.split.valid) == 1
    return data, neg


def _toy_config() -> rt.TrainConfig:
    return rt.TrainConfig(epochs=2, per_class=6, scribbles=6, partials=6, batch_size=16,
                          held_out=2, valid_classes=1, valid_extra=4, net=TINY_NET, seed=3)


def _weights(rec: Recogniser) -> dict[str, torch.Tensor]:
    return {k: v.clone() for k, v in rec.net.state_dict().items()}


class _Stop(Exception):
    pass


def test_training_is_seeded_and_resume_equals_uninterrupted(tmp_path: Path) -> None:
    data, neg = _toy_data(tmp_path)
    config = _toy_config()
    a = rt.train(data, neg, tmp_path / "a", config)
    b = rt.train(data, neg, tmp_path / "b", config)
    wa, wb = _weights(a), _weights(b)
    assert all(torch.equal(wa[k], wb[k]) for k in wa)
    assert a.temperature == b.temperature and a.threshold == b.threshold
    assert Recogniser.load(tmp_path / "a").metadata["held_out_negatives"] == list(
        neg.split.held_out)

    def stop_after_first_epoch(p: rt.Progress) -> None:
        if p.valid is not None and p.epoch == 1:
            raise _Stop

    with pytest.raises(_Stop):
        rt.train(data, neg, tmp_path / "c", config, on_progress=stop_after_first_epoch)
    assert (tmp_path / "c" / rt.CHECKPOINT).is_file()
    assert not (tmp_path / "c" / "model.safetensors").exists()
    with pytest.raises(InputError, match="already holds"):
        rt.train(data, neg, tmp_path / "c", config)
    c = rt.train(data, neg, tmp_path / "c", config, resume=True)
    wc = _weights(c)
    assert all(torch.equal(wa[k], wc[k]) for k in wa)
    assert c.temperature == a.temperature and c.threshold == a.threshold
    with pytest.raises(InputError, match="different training"):
        rt.train(data, neg, tmp_path / "c", rt.TrainConfig(**{**config.__dict__, "seed": 4}),
                 resume=True)


def test_ema_update_warms_up_then_follows_its_decay() -> None:
    net, average = torch.nn.BatchNorm1d(3), torch.nn.BatchNorm1d(3)
    with torch.no_grad():
        net.weight.fill_(2.0)
        net.running_mean.fill_(1.0)
        net.num_batches_tracked.fill_(7)
    rt.ema_update(average, net, 0.99, 0)  # d = min(0.99, 1/10)
    assert torch.allclose(average.weight, torch.full((3,), 0.1 * 1.0 + 0.9 * 2.0))
    assert torch.allclose(average.running_mean, torch.full((3,), 0.9))
    assert int(average.num_batches_tracked) == 7
    before = average.weight.clone()
    rt.ema_update(average, net, 0.5, 10_000)  # d = 0.5
    assert torch.allclose(average.weight, 0.5 * before + 0.5 * 2.0)


def test_the_weight_average_is_saved_and_resumes_exactly(tmp_path: Path) -> None:
    data, neg = _toy_data(tmp_path)
    config = rt.TrainConfig(**{**_toy_config().__dict__, "ema": 0.9})
    a = rt.train(data, neg, tmp_path / "a", config)
    ck = torch.load(tmp_path / "a" / rt.CHECKPOINT, weights_only=True)
    wa = _weights(a)
    assert all(torch.equal(wa[k], ck["ema"][k]) for k in wa)  # the average is what is used
    assert not all(torch.equal(wa[k], ck["net"][k]) for k in wa)  # not the last weights
    assert a.metadata["training"]["config"]["ema"] == 0.9

    def stop_after_first_epoch(p: rt.Progress) -> None:
        if p.valid is not None and p.epoch == 1:
            raise _Stop

    with pytest.raises(_Stop):
        rt.train(data, neg, tmp_path / "c", config, on_progress=stop_after_first_epoch)
    c = rt.train(data, neg, tmp_path / "c", config, resume=True)
    wc = _weights(c)
    assert all(torch.equal(wa[k], wc[k]) for k in wa)
    assert c.temperature == a.temperature and c.threshold == a.threshold
    with pytest.raises(InputError, match="ema"):
        rt.TrainConfig(ema=1.0)


def test_quickdraw_names() -> None:
    assert rt.quickdraw_name("antyoga") == "yoga"
    assert rt.quickdraw_name("diving_board") == "diving board"


@pytest.mark.parametrize("case", ["threads0", "epochs0", "no-data", "style", "none-weight",
                                  "per-class", "channels", "channels-count", "hidden",
                                  "smooth", "ema", "human-repeats", "warp",
                                  "label-smoothing", "precision", "network", "grad-clip"])
def test_recogniser_train_bad_options_exit_2(case: str, tmp_path: Path,
                                             runner: CliRunner) -> None:
    base = ["recogniser", "train", "--data", str(tmp_path / "none.npz"), "--negatives",
            str(tmp_path), "-o", str(tmp_path / "out")]
    extra = {"threads0": ["--threads", "0"], "epochs0": ["--epochs", "0"], "no-data": [],
             "style": ["--style", "fancy"], "none-weight": ["--none-weight", "0"],
             "per-class": ["--per-class", "0"], "channels": ["--channels", "8,x,8,8"],
             "channels-count": ["--channels", "8,8"], "hidden": ["--hidden", "0"],
             "smooth": ["--smooth", "1.5"], "ema": ["--ema", "1"],
             "human-repeats": ["--human-repeats", "0"], "warp": ["--warp", "0.7"],
             "label-smoothing": ["--label-smoothing", "1"],
             "precision": ["--precision", "fp16"], "network": ["--network", "rnn"],
             "grad-clip": ["--grad-clip", "-1"]}[case]
    result = runner.invoke(app, [*base, *extra])
    assert result.exit_code == 2, result.output
    want = {"threads0": "--threads", "epochs0": "--epochs", "no-data": "none.npz",
            "style": "--style", "none-weight": "--none-weight", "per-class": "--per-class",
            "channels": "--channels", "channels-count": "--channels", "hidden": "--hidden",
            "smooth": "--smooth", "ema": "--ema", "human-repeats": "--human-repeats",
            "warp": "--warp", "label-smoothing": "--label-smoothing",
            "precision": "--precision", "network": "--network",
            "grad-clip": "--grad-clip"}[case]
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and want in lines[0]


def test_training_in_quickdraw_style_with_a_none_weight(tmp_path: Path) -> None:
    data, neg = _toy_data(tmp_path)
    base = _toy_config()
    config = rt.TrainConfig(**{**base.__dict__, "none_weight": 0.5,
                               "net": NetConfig(**{**TINY_NET.__dict__, "style": "quickdraw"})})
    rec = rt.train(data, neg, tmp_path / "s", config)
    plain = rt.train(data, neg, tmp_path / "p", base)
    assert not all(torch.equal(a, b) for a, b in zip(
        rec.net.state_dict().values(), plain.net.state_dict().values(), strict=True))
    loaded = Recogniser.load(tmp_path / "s")
    assert loaded.config.style == "quickdraw"
    assert loaded.metadata["training"]["config"]["none_weight"] == 0.5
    with pytest.raises(InputError, match="none_weight"):
        rt.TrainConfig(none_weight=0)


def test_label_smoothing_changes_the_training_and_is_recorded(tmp_path: Path) -> None:
    data, neg = _toy_data(tmp_path)
    base = _toy_config()
    smoothed = rt.train(data, neg, tmp_path / "s",
                        rt.TrainConfig(**{**base.__dict__, "label_smoothing": 0.3}))
    plain = rt.train(data, neg, tmp_path / "p", base)
    assert not all(torch.equal(a, b) for a, b in zip(
        smoothed.net.state_dict().values(), plain.net.state_dict().values(), strict=True))
    assert Recogniser.load(tmp_path / "s").metadata["training"]["config"][
        "label_smoothing"] == 0.3
    # the history's first loss is the smoothed cross-entropy, larger than the plain one
    first = [rt.train(data, neg, tmp_path / f"e{e}", rt.TrainConfig(
        **{**base.__dict__, "epochs": 1, "label_smoothing": e})).metadata[
        "training"]["history"][0]["train_loss"] for e in (0.0, 0.5)]
    assert first[1] > first[0]
    for bad in (1.0, -0.1, float("nan")):
        with pytest.raises(InputError, match="label_smoothing"):
            rt.TrainConfig(label_smoothing=bad)


def test_bf16_training_changes_the_arithmetic_only_and_is_recorded(tmp_path: Path) -> None:
    data, neg = _toy_data(tmp_path)
    base = _toy_config()
    bf16 = rt.train(data, neg, tmp_path / "b", rt.TrainConfig(**{**base.__dict__,
                                                                 "precision": "bf16"}))
    plain = rt.train(data, neg, tmp_path / "p", base)
    states = list(zip(bf16.net.state_dict().values(), plain.net.state_dict().values(),
                      strict=True))
    assert not all(torch.equal(a, b) for a, b in states)
    assert all(a.dtype == b.dtype for a, b in states)  # the weights stay fp32
    first = [r.metadata["training"]["history"][0]["train_loss"] for r in (bf16, plain)]
    assert first[0] == pytest.approx(first[1], rel=0.05)
    assert Recogniser.load(tmp_path / "b").metadata["training"]["config"][
        "precision"] == "bf16"
    with pytest.raises(InputError, match="--precision"):
        rt.TrainConfig(precision="fp16")


def test_a_cpu_training_keeps_freed_memory(tmp_path: Path,
                                           monkeypatch: pytest.MonkeyPatch) -> None:
    data, neg = _toy_data(tmp_path)
    calls: list[bool] = []
    monkeypatch.setattr(rt, "keep_freed_memory", lambda: calls.append(True) or True)
    rt.train(data, neg, tmp_path / "k", rt.TrainConfig(**{**_toy_config().__dict__,
                                                          "epochs": 1}))
    assert calls == [True]


def test_recogniser_train_options_reach_the_config(tmp_path: Path, runner: CliRunner,
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    data, neg = _toy_data(tmp_path)
    seen: dict[str, rt.TrainConfig] = {}

    def fake_train(_data, _neg, _out, config, **_kw):
        seen["config"] = config
        return _tiny()

    monkeypatch.setattr(rt, "load_teacher_sources", lambda _paths: (data, (24,)))
    monkeypatch.setattr(rt, "load_negatives", lambda *_a: neg)
    monkeypatch.setattr(rt, "train", fake_train)
    result = runner.invoke(app, ["recogniser", "train", "--data", "x.npz", "--negatives",
                                 str(tmp_path), "-o", str(tmp_path / "o"), "--per-class", "7",
                                 "--channels", "8,16,24,32", "--hidden", "64", "--epochs", "3",
                                 "--jitter-scribbles", "--none-classes",
                                 "--balance-sources", "--order-channel", "--smooth", "0.5",
                                 "--warp", "0.05",
                                 "--ema", "0.99", "--human-repeats", "3",
                                 "--label-smoothing", "0.1", "--precision", "bf16",
                                 "--network", "sequence", "--grad-clip", "1"])
    assert result.exit_code == 0, result.output
    config = seen["config"]
    assert config.augment == ra.Augment(smooth=0.5, warp=0.05)
    assert (config.per_class, config.epochs, config.jitter_scribbles) == (7, 3, True)
    assert config.none_classes and config.balance_sources and config.net.order_channel
    assert config.ema == 0.99 and config.human_repeats == 3
    assert config.label_smoothing == 0.1 and config.precision == "bf16"
    assert config.network == "sequence" and config.grad_clip == 1.0
    assert config.net.channels == (8, 16, 24, 32) and config.net.hidden == 64
    result = runner.invoke(app, ["recogniser", "train", "--data", "x.npz", "--negatives",
                                 str(tmp_path), "-o", str(tmp_path / "o2")])
    assert result.exit_code == 0, result.output
    assert seen["config"] == rt.TrainConfig()


def test_jitter_scribbles_are_an_agents_random_walks() -> None:
    plain = [ra.scribble(make_rng(s)) for s in range(60)]
    assert all(len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
               for a, b in zip(plain, [ra.scribble(make_rng(s), False) for s in range(60)],
                               strict=True))
    jittery = [ra.scribble(make_rng(s), True) for s in range(60)]
    walks = [j for j in jittery if len(j) == 1 and len(j[0]) >= 11 and not j[0][0].any()]
    assert 5 <= len(walks) <= 30  # about a quarter
    for w in walks:
        turns = np.diff(np.arctan2(*np.diff(w[0], axis=0).T[::-1]))
        assert np.abs(np.angle(np.exp(1j * turns))).mean() > 1.0  # no smooth heading


def test_a_checkpoint_from_before_a_new_field_still_resumes(tmp_path: Path) -> None:
    data, neg = _toy_data(tmp_path)
    config = _toy_config()

    def stop_after_first_epoch(p: rt.Progress) -> None:
        if p.valid is not None and p.epoch == 1:
            raise _Stop

    with pytest.raises(_Stop):
        rt.train(data, neg, tmp_path / "c", config, on_progress=stop_after_first_epoch)
    path = tmp_path / "c" / rt.CHECKPOINT
    ck = torch.load(path, weights_only=True)
    del ck["config"]["jitter_scribbles"]  # as written before the fields existed
    del ck["config"]["augment"]["smooth"]
    torch.save(ck, path)
    rt.train(data, neg, tmp_path / "c", config, resume=True)
    with pytest.raises(_Stop):
        rt.train(data, neg, tmp_path / "d", config, on_progress=stop_after_first_epoch)
    with pytest.raises(InputError, match="different training"):
        rt.train(data, neg, tmp_path / "d", rt.TrainConfig(**{**config.__dict__,
                                                             "jitter_scribbles": True}),
                 resume=True)


def test_smoothing_augmentation_smooths_every_stroke_and_is_checked() -> None:
    s3 = polylines_to_stroke3([np.array([[0, 0], [10, 8], [20, -6], [30, 9], [40, 0]]),
                               np.array([[0, 30], [15, 42], [30, 28]])])
    still = {"flip": 0.0, "rotation": 0.0, "aspect": 0.0, "stroke_drop": 0.0, "truncate": 0.0}
    plain = ra.augment(s3, make_rng(0), ra.Augment(**still))
    smooth = ra.augment(s3, make_rng(0), ra.Augment(**still, smooth=1.0))
    assert len(smooth) == len(plain) == 2
    for a, b in zip(plain, smooth, strict=True):
        np.testing.assert_allclose(b, smooth_polyline(a), atol=1e-5)
        np.testing.assert_allclose(b[[0, -1]], a[[0, -1]], atol=1e-5)
        assert np.abs(np.diff(b[:, 1])).sum() < np.abs(np.diff(a[:, 1])).sum()
    # off, it draws nothing: the same stream as a configuration without the field
    for seed in range(5):
        a = ra.augment(s3, make_rng(seed), ra.Augment())
        b = ra.augment(s3, make_rng(seed), ra.Augment(smooth=0.0))
        assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    with pytest.raises(InputError, match="smooth"):
        ra.Augment(smooth=1.5)


def test_warp_bends_within_its_amplitude_and_is_off_by_default() -> None:
    lines = [np.array([[0.0, 0.0], [40.0, 0.0], [40.0, 20.0]]), np.array([[10.0, 10.0]])]
    assert all(np.array_equal(a, b) for a, b in zip(ra.warp(lines, 0.0, (1, 1), (0, 0)),
                                                    lines, strict=True))
    bent = ra.warp(lines, 0.1, (1.0, 0.5), (0.25, 0.0))
    assert [len(p) for p in bent] == [3, 1]
    # side 40; x moves by 4·sin(2π(v + 1/4)), y by 4·sin(2π(u/2)), (u, v) = point / 40
    u, v = 40.0 / 40, 20.0 / 40
    want = [40 + 4 * np.sin(2 * np.pi * (v + 0.25)), 20 + 4 * np.sin(2 * np.pi * 0.5 * u)]
    np.testing.assert_allclose(bent[0][2], want, atol=1e-12)
    moved = np.abs(np.concatenate(bent) - np.concatenate(lines))
    assert moved.max() <= 4 + 1e-12 and moved.max() > 1
    s3 = polylines_to_stroke3(lines)
    still = {"flip": 0.0, "rotation": 0.0, "aspect": 0.0, "stroke_drop": 0.0, "truncate": 0.0}
    plain = ra.augment(s3, make_rng(3), ra.Augment(**still))
    warped = ra.augment(s3, make_rng(3), ra.Augment(**still, warp=0.2))
    assert not all(np.allclose(a, b) for a, b in zip(plain, warped, strict=True))
    for seed in range(5):  # off, it draws nothing: the stream of a config without the field
        a = ra.augment(s3, make_rng(seed), ra.Augment())
        b = ra.augment(s3, make_rng(seed), ra.Augment(warp=0.0))
        assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    with pytest.raises(InputError, match="warp"):
        ra.Augment(warp=0.6)


# ----------------------------------------------------------------------------- none classes


def test_grouped_none_sums_the_probabilities_of_its_outputs() -> None:
    rng = make_rng(5)
    logits = rng.normal(0, 3, (50, 7))  # 3 classes + 4 outputs that are "none"
    labels = rng.integers(0, 4, 50)
    p = rmod.softmax_t(logits, 0.8, 3)
    full = rmod.softmax_t(logits, 0.8)
    assert p.shape == (50, 4) and np.allclose(p.sum(axis=1), 1.0)
    assert np.allclose(p[:, :3], full[:, :3]) and np.allclose(p[:, 3], full[:, 3:].sum(axis=1))
    want = -np.log(p[np.arange(50), labels]).mean()
    assert rt.nll(logits, labels, 0.8, 3) == pytest.approx(want, rel=1e-12)
    # one "none" output: the grouped and the plain NLL are the same thing
    assert rt.nll(logits[:, :4], labels, 0.8, 3) == pytest.approx(rt.nll(logits[:, :4], labels,
                                                                          0.8))
    t = rt.fit_temperature(logits, labels, 3)
    assert rt.nll(logits, labels, t, 3) <= rt.nll(logits, labels, 1.0, 3) + 1e-12


def test_training_with_none_classes_saves_and_loads_its_outputs(tmp_path: Path) -> None:
    data, neg = _toy_data(tmp_path)
    assert neg.train_class is not None and len(neg.train_class) == len(neg.train)
    assert sorted(set(neg.train_class.tolist())) == list(range(len(neg.split.train)))
    config = rt.TrainConfig(**{**_toy_config().__dict__, "none_classes": True})
    plan = rt._epoch_plan(data, neg, config, make_rng(0))
    human = sorted({y for k, _i, y in plan if k == rt.HUMAN})
    assert human == [len(CLASSES) + 1 + j for j in range(len(neg.split.train))]
    assert {y for k, _i, y in plan if k in (rt.SCRIBBLE, rt.PARTIAL)} == {len(CLASSES)}
    # each human drawing enters an epoch human_repeats times, the rest of the plan as at 1
    thrice = rt._epoch_plan(data, neg, rt.TrainConfig(**{**config.__dict__,
                                                         "human_repeats": 3}), make_rng(0))
    count = Counter(i for k, i, _y in thrice if k == rt.HUMAN)
    assert set(count) == set(range(len(neg.train))) and set(count.values()) == {3}
    assert Counter(k for k, _i, _y in thrice) == Counter(
        {**Counter(k for k, _i, _y in plan), rt.HUMAN: 3 * len(neg.train)})
    with pytest.raises(InputError, match="human_repeats"):
        rt.TrainConfig(human_repeats=0)
    rec = rt.train(data, neg, tmp_path / "nc", config)
    n_none = 1 + len(neg.split.train)
    assert rec.none_outputs == n_none and rec.net.out.out_features == len(CLASSES) + n_none
    loaded = Recogniser.load(tmp_path / "nc")
    assert loaded.none_outputs == n_none
    assert loaded.metadata["training"]["none_outputs"][1:] == list(neg.split.train)
    sketches = data.valid.sketches
    probs = loaded.probabilities(sketches)
    assert probs.shape == (len(sketches), len(CLASSES) + 1)
    assert np.allclose(probs.sum(axis=1), 1.0)
    assert loaded.labels[-1] == NONE and len(loaded.classify(sketches, top=4)[0].top) == 4
    # a config that claims more "none" outputs than the weights hold is refused
    doc = json.loads((tmp_path / "nc" / "config.json").read_text())
    doc["none_outputs"] = n_none + 1
    (tmp_path / "nc" / "config.json").write_text(json.dumps(doc))
    with pytest.raises(ModelFormatError, match=r"config\.json"):
        Recogniser.load(tmp_path / "nc")
    doc["none_outputs"] = "two"
    (tmp_path / "nc" / "config.json").write_text(json.dumps(doc))
    with pytest.raises(ModelFormatError, match="none_outputs"):
        Recogniser.load(tmp_path / "nc")


def test_balanced_sources_draw_each_class_equally_from_each_file(tmp_path: Path) -> None:
    data, neg = _toy_data(tmp_path)  # 24 train samples, 8 a class
    sources = (18, 6)  # two files: the first 18 samples and the last 6 (2 a class)
    config = rt.TrainConfig(**{**_toy_config().__dict__, "balance_sources": True})
    plan = rt._epoch_plan(data, neg, config, make_rng(0), sources)
    pos = [i for k, i, _y in plan if k == rt.POSITIVE]
    assert len(pos) == config.per_class * len(CLASSES)
    late = sum(i >= 18 for i in pos)
    assert late == 3 * len(CLASSES)  # half of each class's 6 from the 2-a-class file
    plain = rt._epoch_plan(data, neg, _toy_config(), make_rng(0), sources)
    assert sum(i >= 18 for k, i, _y in plain if k == rt.POSITIVE) < late
    with pytest.raises(DataFormatError, match="sources"):
        rt._epoch_plan(data, neg, config, make_rng(0), (10, 6))
    with pytest.raises(DataFormatError, match="sources"):
        rt._epoch_plan(data, neg, config, make_rng(0))
    merged, sizes = rt.load_teacher_sources([save_labelled(tmp_path / "a.npz", data),
                                             save_labelled(tmp_path / "b.npz", data)])
    assert sizes == (24, 24) and len(merged.train.sketches) == 48


def test_the_order_channel_inks_strokes_by_their_order(tmp_path: Path) -> None:
    first = np.array([[4.0, 4.0], [60.0, 4.0]])  # a line along the top
    second = np.array([[4.0, 60.0], [60.0, 60.0]])  # then one along the bottom
    spec = RasterSpec(size=32, supersample=1)
    plain = rasterise(polylines_to_stroke3([first, second]), spec)
    order = rasterise(polylines_to_stroke3([first, second]), spec, by_order=True)
    assert np.array_equal(plain > 0, order > 0)  # the same pixels
    assert order[:8].max() == pytest.approx(1.0) and order[24:].max() == pytest.approx(
        0.25, abs=0.01)
    net_cfg = NetConfig(**{**TINY_NET.__dict__, "order_channel": True})
    x = rmod.input_rasters([polylines_to_stroke3([first, second])], net_cfg)
    assert x.shape == (1, 2, 32, 32) and np.allclose(x[0, 1], rasterise(
        polylines_to_stroke3([first, second]), net_cfg.raster, by_order=True))
    assert rmod.input_rasters([polylines_to_stroke3([first])], TINY_NET).shape == (1, 1, 32, 32)
    data, neg = _toy_data(tmp_path)
    config = rt.TrainConfig(**{**_toy_config().__dict__, "net": net_cfg})
    rec = rt.train(data, neg, tmp_path / "o", config)
    loaded = Recogniser.load(tmp_path / "o")
    assert loaded.config.order_channel and loaded.net.features[0].in_channels == 2
    assert np.allclose(loaded.probabilities(data.valid.sketches),
                       rec.probabilities(data.valid.sketches), atol=0.05)  # float16


def test_recogniser_train_help_defaults_are_the_dataclasses() -> None:
    # the CLI imports the training module lazily (torch), so its help states the defaults
    # by hand; this keeps each one equal to the field it stands for
    import re

    import typer

    command = typer.main.get_command(app).commands["recogniser"].commands["train"]
    fields = {"epochs": (rt.TrainConfig, "epochs"), "per_class": (rt.TrainConfig, "per_class"),
              "channels": (NetConfig, "channels"), "hidden": (NetConfig, "hidden"),
              "smooth": (ra.Augment, "smooth"), "warp": (ra.Augment, "warp"),
              "human_repeats": (rt.TrainConfig, "human_repeats"),
              "label_smoothing": (rt.TrainConfig, "label_smoothing"),
              "ema": (rt.TrainConfig, "ema"), "precision": (rt.TrainConfig, "precision"),
              "network": (rt.TrainConfig, "network"), "grad_clip": (rt.TrainConfig, "grad_clip")}
    helps = {p.name: p.help or "" for p in command.params}
    for option, (cls, name) in fields.items():
        stated = re.search(r"\[default: ([^\]]+)\]", helps[option])
        assert stated, option
        value = getattr(cls(), name)
        if isinstance(value, tuple):
            assert stated.group(1) == ",".join(map(str, value)), option
        elif isinstance(value, str):
            assert stated.group(1) == value, option
        else:
            assert float(stated.group(1)) == float(value), option
