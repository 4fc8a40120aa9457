"""The Torrance battery and its pure scoring rules, on hand-built strokes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vinci_cli.creativity import measures, subjects
from vinci_cli.creativity import run as battery_run
from vinci_cli.creativity.items import COMPLETION_SHAPES, battery, figure_gap, find_item
from vinci_cli.errors import InputError
from vinci_cli.sketch.strokes import concat, ink_length, polylines_to_stroke3

CFG = measures.ScoringConfig()


def _open_circle() -> tuple[np.ndarray, tuple]:
    """A 'C': a circle of radius 50 with a gap between two ends 50 px apart."""
    item = find_item("completion-open-circle")
    return item.seed, item.gap


def _respond(seed: np.ndarray, *lines: np.ndarray) -> tuple[np.ndarray, int]:
    """The seed followed by new pen-down lines (absolute points), as one stroke-3."""
    from vinci_cli.sketch.strokes import to_absolute

    end = to_absolute(seed)[-1]
    tail = polylines_to_stroke3([np.asarray(line, dtype=np.float64) for line in lines],
                                origin=(float(end[0]), float(end[1])))
    return concat(seed, tail), len(seed)


# ----------------------------------------------------------------------------- battery


def test_battery_has_the_three_activities_and_both_forms() -> None:
    b = battery("B")
    a = battery("A")
    assert [i.activity for i in b].count("construction") == 1
    assert [i.activity for i in b].count("completion") == len(COMPLETION_SHAPES)
    assert b[-1].name == "repeated-circles" and b[-1].shape == "circle"
    assert a[-1].name == "repeated-parallel-lines" and a[-1].shape == "parallel-lines"
    assert len({i.name for i in b}) == len(b)
    assert all(i.gap is not None for i in b if i.activity == "completion")
    assert all(i.gap is None for i in b if i.activity != "completion")
    # Same figures every time.
    assert all(np.array_equal(x.seed, y.seed) for x, y in zip(b, battery("B"), strict=True))


def test_bad_form_and_item() -> None:
    with pytest.raises(InputError, match="--form"):
        battery("C")
    with pytest.raises(InputError, match="unknown Torrance item 'nope'; items:"):
        find_item("nope")


def test_gap_of_multi_stroke_figure_is_the_nearest_pair_of_ends() -> None:
    corner = polylines_to_stroke3([[(0, 0), (0, 90)], [(10, 100), (100, 100)]])
    assert figure_gap(corner) == ((0.0, 90.0), (10.0, 100.0))
    single = polylines_to_stroke3([[(0, 0), (5, 5), (9, 0)]])
    assert figure_gap(single) == ((0.0, 0.0), (9.0, 0.0))


# ----------------------------------------------------------------------------- closure


def test_straight_early_closure_is_premature() -> None:
    seed, gap = _open_circle()
    resp, n = _respond(seed, [gap[1], gap[0]])  # one straight line across the gap
    c = measures.premature_closure(resp, n, gap, CFG)
    assert (c.score, c.reason, c.stroke) == (0, "straight-early", 0)
    assert c.ratio == pytest.approx(1.0, abs=1e-3)


def test_wiggly_late_closure_scores_one() -> None:
    seed, gap = _open_circle()
    p, q = np.asarray(gap[0]), np.asarray(gap[1])
    t = np.linspace(0, 1, 40)[:, None]
    normal = np.array([-(p - q)[1], (p - q)[0]]) / np.hypot(*(p - q))
    wiggle = q + t * (p - q) + 8 * np.sin(6 * np.pi * t) * normal
    ear = [(-10, -80), (0, -95), (10, -80)]  # an unrelated first stroke
    resp, n = _respond(seed, ear, wiggle)
    c = measures.premature_closure(resp, n, gap, CFG)
    assert (c.score, c.reason, c.stroke) == (1, "late", 1)
    # The same wiggle as the first stroke: early but not straight.
    resp2, n2 = _respond(seed, wiggle)
    c2 = measures.premature_closure(resp2, n2, gap, CFG)
    assert (c2.score, c2.reason) == (1, "irregular")
    assert c2.ratio > CFG.straightness


def test_open_figure_scores_two() -> None:
    seed, gap = _open_circle()
    resp, n = _respond(seed, [(-20, 0), (20, 0)], [(0, -20), (0, 20)])  # a cross inside
    assert measures.premature_closure(resp, n, gap, CFG) == measures.Closure(2, "open", None, None)
    # No new ink at all is open too.
    assert measures.premature_closure(seed, len(seed), gap, CFG).score == 2


def test_closure_absorbed_into_a_larger_form_scores_two() -> None:
    seed, gap = _open_circle()
    p, q = gap
    big = [q, p, (80, -80), (120, 0), (80, 80), (0, 120)]  # closes, then draws on and on
    resp, n = _respond(seed, big)
    c = measures.premature_closure(resp, n, gap, CFG)
    assert (c.score, c.reason) == (2, "absorbed")


def test_closure_by_two_touching_strokes_is_multi_stroke() -> None:
    seed, gap = _open_circle()
    p, q = np.asarray(gap[0]), np.asarray(gap[1])
    mid = (p + q) / 2 + np.array([0.0, -30.0])  # a tent over the gap in two strokes
    resp, n = _respond(seed, [q, mid], [mid, p])
    c = measures.premature_closure(resp, n, gap, CFG)
    assert (c.score, c.reason) == (1, "multi-stroke")


# ----------------------------------------------------------------------------- validity


def test_builds_on_seed() -> None:
    seed = find_item("construction").seed
    inside, n = _respond(seed, [(-20, -10), (20, -10)], [(-20, 10), (20, 10)])
    v = measures.builds_on_seed(inside, n, CFG)
    assert v.ok and v.new_ink == pytest.approx(80.0, rel=1e-4)
    far, n2 = _respond(seed, [(500, 500), (560, 500)])
    v2 = measures.builds_on_seed(far, n2, CFG)
    assert v2.enough_ink and not v2.touches and not v2.ok
    tiny, n3 = _respond(seed, [(0, 0), (3, 0)])
    v3 = measures.builds_on_seed(tiny, n3, CFG)
    assert v3.touches and not v3.enough_ink
    v4 = measures.builds_on_seed(seed, len(seed), CFG)
    assert v4.new_ink == 0 and not v4.ok


# ----------------------------------------------------------------------------- other measures


def test_originality_points_follow_the_thresholds() -> None:
    assert measures.originality_points(0.30, CFG) == 0
    assert measures.originality_points(0.05, CFG) == 0
    assert measures.originality_points(0.049, CFG) == 1
    assert measures.originality_points(0.02, CFG) == 1
    assert measures.originality_points(0.019, CFG) == 2
    loose = measures.ScoringConfig(frequent=0.2, rare=0.1)
    assert measures.originality_points(0.15, loose) == 1
    with pytest.raises(InputError):
        measures.ScoringConfig(frequent=0.01, rare=0.02)
    with pytest.raises(InputError, match="originality-pool"):
        measures.ScoringConfig(originality_pool="world")


def test_shares_flexibility_and_semantic_diversity() -> None:
    labels = ["cat"] * 6 + ["dog"] * 3 + ["owl"]
    assert measures.class_shares(labels) == {"cat": 0.6, "dog": 0.3, "owl": 0.1}
    assert measures.flexibility(labels) == 3
    assert measures.semantic_diversity(np.tile([1.0, 0.0, 0.0], (4, 1))) == pytest.approx(0.0)
    assert measures.semantic_diversity(np.eye(4)) == pytest.approx(math.log(4))
    assert measures.semantic_diversity(np.zeros((0, 3))) == 0.0


def test_elaboration_counts_what_follows_the_first_recognisable_prefix() -> None:
    seed = find_item("construction").seed
    resp, n = _respond(seed, [(-20, 0), (20, 0)], [(0, -20), (0, 20)], [(-5, -5), (5, 5)])
    ends = measures.stroke_ends(resp, n)
    assert len(ends) == 3 and ends[-1] == len(resp)
    e = measures.elaboration(resp, ends[0])  # recognisable after the first new stroke
    assert e.strokes == 2
    assert e.ink == pytest.approx(40.0 + math.hypot(10, 10), rel=1e-4)
    assert measures.elaboration(resp, ends[-1]) == measures.Elaboration(0, 0.0, len(resp))
    assert measures.elaboration(resp, None) == measures.Elaboration(0, 0.0, None)
    assert measures.added_ink(resp, n) == pytest.approx(ink_length(resp) - ink_length(seed))


# ----------------------------------------------------------------------------- gaming checks


def _sheep() -> np.ndarray:
    """A sheep-like closed contour: a woolly (bumpy) body, 160 × 90 px."""
    t = np.linspace(0, 2 * np.pi, 60)
    r = 1 + 0.08 * np.sin(9 * t)
    return np.column_stack([80 * r * np.cos(t), 45 * r * np.sin(t)])


@pytest.mark.parametrize(("lines", "straight"), [
    ([[(-60, 0), (60, 0)]], True),
    # a freehand line: 4 px of wobble over 120 px (3 %)
    ([np.column_stack([np.linspace(-60, 60, 40), 4 * np.sin(np.linspace(0, 9, 40))])], True),
    ([[(-60, 0), (0, 0)], [(10, 1), (60, 2)]], True),  # a dashed line is one line
    ([[(-60, -60), (60, 60), (-60, -60), (60, 60)]], True),  # retraced
    ([np.column_stack([np.linspace(-60, 60, 40), 9 * np.sin(np.linspace(0, 9, 40))])], False),
    ([[(0, 0), (100, 0), (100, 100)]], False),  # an L
    ([np.column_stack([50 * np.cos(np.linspace(0, 6.3, 50)),
                       50 * np.sin(np.linspace(0, 6.3, 50))])], False),  # a circle
    ([[(0, 0), (100, 0)], [(0, 50), (100, 50)]], False),  # two parallel lines far apart
    ([_sheep()], False),
])
def test_single_straight_line(lines, straight) -> None:
    seed = find_item("construction").seed
    resp, n = _respond(seed, *lines)
    assert measures.single_straight_line(resp, n) is straight
    assert measures.added_pen_strokes(resp, n) == len(lines)


def test_gaming_checks_ignore_pen_up_moves_and_the_seed() -> None:
    seed = find_item("construction").seed
    line, n = _respond(seed, [(-60, 0), (60, 0)])
    # Pen-up moves far away (one-point runs) are not ink: still one straight stroke.
    moved = np.vstack([line, [[300, 200, 1], [-50, 400, 1]]]).astype(np.float32)
    assert measures.single_straight_line(moved, n)
    assert measures.added_pen_strokes(moved, n) == 1
    # The seed alone, or only moves after it: no stroke, and no line (no ink is invalid).
    for s3 in (seed, np.vstack([seed, [[40, 0, 1], [0, 40, 1]]]).astype(np.float32)):
        assert measures.added_pen_strokes(s3, len(seed)) == 0
        assert not measures.single_straight_line(s3, len(seed))
    # Read as added ink (no seed rows), the egg itself is no line.
    assert not measures.single_straight_line(seed, 0)
    with pytest.raises(InputError, match="line_tolerance"):
        measures.ScoringConfig(line_tolerance=-0.1)


def test_added_pen_strokes_at_the_seed_boundary() -> None:
    from vinci_cli.sketch.render import pen_runs

    seed = polylines_to_stroke3([[(0, 0), (10, 0)]])
    open_end = seed.copy()
    open_end[-1, 2] = 0  # the seed ends with the pen down
    tail = np.array([[50, 0, 1], [0, 30, 0], [20, 0, 1]], np.float32)
    # Pen down at the seed's end: the first new row draws on from it (a stroke), then a move
    # and one more line. Pen up: the first new row is a move, so one stroke.
    for s, strokes, ink in ((open_end, 2, 70.0), (seed, 1, 20.0)):
        s3 = np.vstack([s, tail]).astype(np.float32)
        assert measures.added_pen_strokes(s3, len(s)) == strokes
        assert measures.added_ink(s3, len(s)) == pytest.approx(ink)
        # The renderer's non-seed lines agree (runs of one point are moves, not ink).
        assert strokes == sum(not r.seed and len(r.points) > 1 for r in pen_runs(s3, len(s)))
    # Drawn on from an open seed end, the continuation's line includes the seed's end point.
    s3 = np.vstack([open_end, [[50, 0, 1]]]).astype(np.float32)
    assert measures.single_straight_line(s3, len(open_end))
    assert measures.added_pen_strokes(s3, len(open_end)) == 1
    three, n = _respond(find_item("construction").seed, [(-20, 0), (20, 0)], [(0, -20), (0, 20)],
                        [(-5, -5), (5, 5)])
    assert measures.added_pen_strokes(three, n) == 3


def test_composite_is_mean_z_against_the_population() -> None:
    rows = [
        measures.response_measures(True, True, 2, 3.0, 4, None),
        measures.response_measures(True, False, 0, 1.0, 0, None),
        measures.response_measures(False, False, 0, None, 0, None),
    ]
    assert rows[2]["surprise"] is None and rows[2]["originality"] == 0.0
    filled = measures.fill_surprise(rows)
    assert filled[2]["surprise"] == 1.0
    ref = measures.norms(filled)
    assert ref.mean["fluency"] == pytest.approx(2 / 3)
    best = measures.composite(filled[:1], ref)
    worst = measures.composite(filled[2:], ref)
    assert best > 0 > worst
    assert measures.composite(filled, ref) == pytest.approx(0.0, abs=1e-12)
    assert measures.zscore(5.0, "closure", ref) is None  # no closure measure on this item


# ----------------------------------------------------------------------------- runs (shared)

from tests.conftest import SHARED_MODELS  # noqa: E402

BANK = ",".join(str(SHARED_MODELS / f"{c}.gen.json") for c in ("sheep", "bird", "rabbit"))
needs_models = pytest.mark.skipif(
    not SHARED_MODELS.is_dir(), reason=f"needs the shared models at {SHARED_MODELS}"
)


def _cli(runner, *args: str):
    from vinci_cli.cli import app

    return runner.invoke(app, list(args))


def _run_args(out, *extra: str) -> list[str]:
    return [
        "torrance", "-o", str(out),
        "--model", f"{SHARED_MODELS / 'sheep.gen.json'}@0.25",
        "--model", str(SHARED_MODELS / "bird.gen.json"),
        "--bank", BANK, "--reference", str(SHARED_MODELS / "sheep.gen.json"),
        "--item", "construction", "--item", "completion-open-circle",
        "-n", "2", "--max-len", "40", "--seed", "7", *extra,
    ]


@pytest.mark.shared
@needs_models
def test_cli_run_writes_scores_pictures_and_report(runner, tmp_path) -> None:
    import json

    out = tmp_path / "rep"
    res = _cli(runner, *_run_args(out))
    assert res.exit_code == 0, res.stderr
    assert "report:" in res.stdout
    doc = json.loads((out / "scores.json").read_text())
    assert doc["format"] == "vinci-torrance" and doc["form"] == "B"
    assert [s["name"] for s in doc["subjects"]] == ["sheep@0.25", "bird@0.5"]
    assert len(doc["responses"]) == 2 * 2 * 2
    assert doc["bank"]["classes"] == ["sheep", "bird", "rabbit"]
    assert doc["failures"] == []
    for r in doc["responses"]:
        assert (out / r["svg"]).is_file() and (out / r["png"]).is_file()
        assert r["strokes"][: r["n_seed"]] == doc["items"][
            [i["name"] for i in doc["items"]].index(r["item"])
        ]["seed"]
        assert (r["closure"] is None) == (r["item"] == "construction")
        if r["valid"]:
            assert r["surprise"] is not None and r["class_share"] > 0
        else:
            assert r["originality"] == 0 and r["surprise"] is None
        assert r["added_strokes"] == measures.added_pen_strokes(r["strokes"], r["n_seed"])
        assert isinstance(r["straight_line"], bool)
    for s in doc["subjects"]:
        mine = [r for r in doc["responses"] if r["subject"] == s["name"]]
        assert s["fluency"] == sum(r["valid"] for r in mine)
        assert s["added_strokes"] == pytest.approx(np.mean([r["added_strokes"] for r in mine]))
        inked = [r["straight_line"] for r in mine if r["new_ink"] > 0]
        assert s["straight_line_share"] == (pytest.approx(np.mean(inked)) if inked else None)
        assert set(s["items"]) == {"construction", "completion-open-circle"}
    page = (out / "index.html").read_text()
    assert page.count('<svg class="response"') == len(doc["responses"])
    assert 'id="subject-table"' in page
    assert 'data-key="added_strokes"' in page and 'data-key="straight_line_share"' in page
    assert "http://" not in page.replace('xmlns="http://www.w3.org', "").replace(
        'xmlns:ev="http://www.w3.org', "").replace('xmlns:xlink="http://www.w3.org', "")
    # Same seed, same run.
    again = tmp_path / "again"
    assert _cli(runner, *_run_args(again)).exit_code == 0
    assert json.loads((again / "scores.json").read_text()) == doc


@pytest.mark.shared
@needs_models
def test_partly_failed_run_still_writes_the_report(runner, tmp_path, monkeypatch) -> None:
    import json

    real = subjects.Responder.respond

    def flaky(self, item, n, seed):
        if self.subject.name.startswith("bird") and item.name == "construction":
            raise RuntimeError("the pen broke")
        return real(self, item, n, seed)

    monkeypatch.setattr(subjects.Responder, "respond", flaky)
    out = tmp_path / "rep"
    res = _cli(runner, *_run_args(out))
    assert res.exit_code == 1
    assert "1 part(s) of the run failed" in res.stderr and "the pen broke" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
    doc = json.loads((out / "scores.json").read_text())
    assert doc["failures"] == [{"subject": "bird@0.5", "item": "construction",
                                "error": "RuntimeError: the pen broke"}]
    assert len(doc["responses"]) == 6
    page = (out / "index.html").read_text()
    assert 'id="failures"' in page and "the pen broke" in page


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--model", "no-such-model"], "model 'no-such-model'"),
        (["--agent", "/no/such/run"], "--agent /no/such/run: no such run directory"),
        (["--model", "x", "--form", "C"], "--form"),
        (["--model", "x", "--item", "nope"], "unknown Torrance item 'nope'"),
        (["--model", "x", "--responses", "0"], "--responses must be at least 1"),
        (["--model", "x@-1"], "temperature must be > 0"),
        ([], "give at least one subject"),
        (["--model", "x", "--guidance", "-1"], "--guidance must be a number >= 0 or 'own'"),
        (["--model", "x", "--guidance", "lots"], "--guidance must be a number >= 0 or 'own'"),
    ],
)
def test_cli_bad_input_is_one_line_exit_2(runner, tmp_path, args, needle) -> None:
    res = _cli(runner, "torrance", "-o", str(tmp_path / "r"), "--bank", "a,b", *args)
    assert res.exit_code == 2, (res.stdout, res.stderr)
    assert needle in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
    assert "Traceback" not in res.stderr


def test_cli_list_and_missing_output(runner) -> None:
    res = _cli(runner, "torrance", "--list")
    assert res.exit_code == 0
    for name in ("construction", "completion-hook", "repeated-circles",
                 "repeated-parallel-lines"):
        assert name in res.stdout
    res = _cli(runner, "torrance", "--model", "x")
    assert res.exit_code == 2 and "--output" in res.stderr


@pytest.fixture(scope="module")
def agent_run(tmp_path_factory):
    """A tiny real DDPG run (2 episodes of 10 strokes, no encoder): a subject to test."""
    from typer.testing import CliRunner

    from vinci_cli.cli import app

    root = tmp_path_factory.mktemp("agent")
    cfg = root / "train.toml"
    cfg.write_text('max_strokes = 10\n[env_options]\nencoder = "none"\n')
    run = root / "run"
    res = CliRunner().invoke(app, ["train", "--reward", "black-pixels", "--episodes", "2",
                                   "--config", str(cfg), "--run-dir", str(run)])
    assert res.exit_code == 0, res.stderr
    return run


@pytest.mark.shared
@needs_models
def test_agent_subject_takes_the_test(runner, tmp_path, agent_run) -> None:
    import json

    out = tmp_path / "rep"
    res = _cli(runner, "torrance", "-o", str(out), "--agent", str(agent_run), "--bank", BANK,
               "--reference", "none", "--item", "completion-corner", "-n", "2")
    assert res.exit_code == 0, res.stderr
    doc = json.loads((out / "scores.json").read_text())
    assert doc["subjects"][0]["name"] == "agent:run" and doc["subjects"][0]["kind"] == "agent"
    rs = doc["responses"]
    assert len(rs) == 2 and all(r["closure"] is not None for r in rs)
    seed = find_item("completion-corner").seed
    for r in rs:
        assert np.allclose(np.asarray(r["strokes"])[: len(seed)], seed, atol=1e-3)
        assert len(r["strokes"]) > len(seed)  # the agent drew something


@pytest.mark.shared
@needs_models
def test_agent_with_a_different_observation_size_is_refused(runner, tmp_path,
                                                            agent_run) -> None:
    import json
    import shutil

    bad = tmp_path / "bad"
    shutil.copytree(agent_run, bad)
    cfg = json.loads((bad / "config.json").read_text())
    cfg["env"].update({"encoder": "none", "observation": "raster", "raster_size": 8})
    (bad / "config.json").write_text(json.dumps(cfg))
    res = _cli(runner, "torrance", "-o", str(tmp_path / "r"), "--agent", str(bad),
               "--bank", BANK)
    assert res.exit_code == 2
    assert "trained on observations of size 5, but its environment now gives 64" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1


def _scored(subject: str, item: str, index: int, label: str,
            valid: bool = True) -> battery_run.Scored:
    probs = np.array([0.9, 0.1]) if label == "cat" else np.array([0.1, 0.9])
    return battery_run.Scored(subject, item, index, np.zeros((3, 3), np.float32), 1, label, 0.8,
                              probs, True, measures.Validity(50.0, True, True), valid, 2,
                              measures.Elaboration(1, 10.0, 2), None, 5.0 if valid else None)


def test_population_scores_per_item_or_pooled_over_the_run() -> None:
    items = [find_item("construction"), find_item("repeated-circles")]
    scored = [_scored("a", "construction", i, "cat") for i in range(20)]
    scored.append(_scored("b", "repeated-circles", 0, "dog"))
    scored.append(_scored("b", "repeated-circles", 1, "dog", valid=False))
    per_item = battery_run.population_scores(scored, ["a", "b"], items, ["cat", "dog"], CFG)
    pooled = battery_run.population_scores(scored, ["a", "b"], items, ["cat", "dog"],
                                           measures.ScoringConfig(originality_pool="run"))
    dog = next(r for r in per_item["responses"] if r["label"] == "dog" and r["valid"])
    assert dog["class_share"] == 1.0 and dog["originality"] == 0
    dog = next(r for r in pooled["responses"] if r["label"] == "dog" and r["valid"])
    assert dog["class_share"] == pytest.approx(1 / 21) and dog["originality"] == 1
    b = pooled["subjects"]["b"]
    assert (b["fluency"], b["responses"], b["flexibility"], b["originality"]) == (1, 2, 1, 1.0)
    assert b["validity"] == 0.5 and b["surprise"] == 5.0
    a = per_item["subjects"]["a"]
    assert a["flexibility"] == 1 and a["items"]["construction"]["fluency"] == 20
    assert a["sds"] == pytest.approx(measures.semantic_diversity(np.tile([0.9, 0.1], (20, 1))))


def test_population_scores_report_the_gaming_checks() -> None:
    items = [find_item("construction")]
    seed = items[0].seed
    line, n = _respond(seed, [(-60, 0), (60, 0)])
    cross, _ = _respond(seed, [(-20, 0), (20, 0)], [(0, -20), (0, 20)])
    drawn = [(line, 50.0, True), (cross, 80.0, True), (seed, 0.0, False)]  # the last: no ink
    scored = [
        battery_run.Scored("a", "construction", k, s3, n, "cat", 0.8, np.array([0.9, 0.1]),
                           True, measures.Validity(ink, ok, True), ok, None,
                           measures.Elaboration(0, 0.0, None), None, None)
        for k, (s3, ink, ok) in enumerate(drawn)
    ]
    pop = battery_run.population_scores(scored, ["a"], items, ["cat", "dog"], CFG)
    rows = sorted(pop["responses"], key=lambda r: r["index"])
    assert [(r["added_strokes"], r["straight_line"]) for r in rows] == [
        (1, True), (2, False), (0, False)]
    a = pop["subjects"]["a"]
    assert a["added_strokes"] == pytest.approx(1.0)  # every response, the inkless one too
    assert a["straight_line_share"] == pytest.approx(0.5)  # over the two that added ink
    none = battery_run.population_scores(scored[2:], ["a"], items, ["cat", "dog"], CFG)
    assert none["subjects"]["a"]["straight_line_share"] is None


# ----------------------------------------------------------------------------- newcomer output


def test_composite_reference_says_what_the_composite_is_relative_to() -> None:
    one = measures.composite_reference(1, 4)
    assert "0 by construction" in one and "own responses" in one
    many = measures.composite_reference(3, 4)
    assert "3 subjects" in many and "12 responses per item" in many
    assert "0 by construction" not in many


def test_report_states_the_composite_reference() -> None:
    from vinci_cli.creativity.report import render_html

    items_ = [find_item("construction")]
    scored = [_scored("a", "construction", i, "cat") for i in range(2)]
    pop = battery_run.population_scores(scored, ["a"], items_, ["cat", "dog"], CFG)
    doc = {"form": "B", "seed": 0, "responses_per_item": 2, "items": [
        {"name": "construction", "activity": "construction", "shape": "egg",
         "description": "d"}],
        "bank": {"classes": ["cat", "dog"], "beta": 4.0, "min_margin": 0.2},
        "subjects": [{"name": "a", **pop["subjects"]["a"]}], "responses": [], "failures": []}
    page = render_html(doc)
    assert 'id="composite-note"' in page and "0 by construction" in page


def test_battery_steps_counts_every_tick() -> None:
    from vinci_cli.creativity.bank import BATCH_SIZE

    assert battery_run.battery_steps(2, 3, 4, False) == 2 + 6 + 1 + 1 + 3 + 1
    assert battery_run.battery_steps(1, 11, BATCH_SIZE, True) == 1 + 11 + 2 * 11 + 1 + 11 + 1


def test_help_shows_the_engine_defaults(runner) -> None:
    from vinci_cli.cli import torrance as cli_torrance
    from vinci_cli.creativity.bank import BankConfig

    cfg = battery_run.BatteryConfig
    engine = {"responses": cfg.responses, "seed": cfg.seed,
              "form": cfg.form,
              "temperature": subjects.DEFAULT_TEMPERATURE, "beta": BankConfig.beta,
              "min_margin": BankConfig.min_margin}
    assert cli_torrance.SHOWN_DEFAULTS == {k: str(v) for k, v in engine.items()}
    res = _cli(runner, "torrance", "--help")
    assert res.exit_code == 0
    text = " ".join(res.stdout.replace("│", " ").split())
    assert "Required unless --list" in text and "default: 0.05" in text.replace("(", "")
    assert "completion-open-circle" in text  # --item lists the item names


@pytest.mark.shared
@needs_models
def test_cli_guidance_draws_the_model_subjects_guided_and_says_so(runner, tmp_path) -> None:
    import json

    docs = {}
    for w in ("own", "0"):
        out = tmp_path / f"rep-{w}"
        res = _cli(runner, "torrance", "-o", str(out), "--model", "default@0.5",
                   "--guidance", w, "--item", "construction", "-n", "2", "--max-len", "12",
                   "--reference", "none", "--no-png", "--seed", "3")
        assert res.exit_code == 0, res.stderr
        docs[w] = json.loads((out / "scores.json").read_text())
    subject = docs["own"]["subjects"][0]
    assert subject["name"] == "default@0.5 w=own" and subject["guidance"] == "own"
    assert docs["0"]["subjects"][0]["guidance"] == 0.0
    assert [r["strokes"] for r in docs["own"]["responses"]] != [
        r["strokes"] for r in docs["0"]["responses"]]


def test_cli_run_prints_a_summary_line_and_the_composite_note(runner, tmp_path) -> None:
    out = tmp_path / "rep"
    args = _run_args(out)
    i = args.index("--model", args.index("--model") + 1)
    del args[i : i + 2]  # one subject
    res = _cli(runner, *args)
    assert res.exit_code == 0, res.stderr
    # Not a terminal: no bar, one summary line on stderr.
    assert res.stderr.strip().splitlines() == [
        next(line for line in res.stderr.splitlines() if line.startswith("torrance: "))]
    assert "1 subject(s) × 2 item(s) × 2 response(s) drawn and scored in" in res.stderr
    assert "0 by construction" in res.stdout
    assert "0 by construction" in (out / "index.html").read_text()


@pytest.mark.shared
@needs_models
def test_cli_run_shows_a_progress_bar_on_a_terminal(runner, tmp_path, monkeypatch) -> None:
    from vinci_cli.cli import common

    monkeypatch.setattr(common, "is_tty", lambda: True)
    monkeypatch.setattr("vinci_cli.cli.torrance.is_tty", lambda: True)
    res = _cli(runner, *_run_args(tmp_path / "rep"))
    assert res.exit_code == 0, res.stderr
    assert "torrance" in res.stderr and "done" in res.stderr
    assert "drawn and scored in" not in res.stderr


# ----------------------------------------------------------------- generate-and-test subjects


def test_pick_responses_prefers_the_best_new_idea() -> None:
    scores = [0.2, 0.5, 0.45, -1.0, 0.1]
    labels = ["rain", "rain", "bear", None, "dog"]
    # 0.5 (rain) first; then bear's 0.45 + bonus beats rain's 0.2; then dog, a new idea,
    # beats the repeated rain at 0.2 + 0; the unrecognised one comes last
    assert subjects.pick_responses(scores, labels, 5, 0.5) == [1, 2, 4, 0, 3]
    # without the bonus: by score alone (ties: the earlier candidate)
    assert subjects.pick_responses(scores, labels, 3, 0.0) == [1, 2, 0]
    assert subjects.pick_responses([0.0, 0.0], [None, None], 2, 0.5) == [0, 1]
    with pytest.raises(ValueError, match="3 responses from 2 candidates"):
        subjects.pick_responses([0.0, 0.0], [None, None], 3, 0.5)


def test_best_of_subject_parses_and_keeps_its_best_candidates(monkeypatch) -> None:
    s = subjects.parse_model_subject("best4:default@0.3")
    assert (s.name, s.spec, s.temperature, s.candidates) == ("best4:default@0.3", "default",
                                                             0.3, 4)
    assert subjects.parse_model_subject("default").candidates == 1
    with pytest.raises(InputError, match="best0:default"):
        subjects.parse_model_subject("best0:default")
    # the candidates are the same drawer's; the responses are those the search keeps
    scored: list[float] = []

    class Longest:
        """Tests candidates by their number of new rows (and names no class)."""

        last_label = None

        def __call__(self, sketch) -> float:
            scored.append(float(len(sketch.strokes) - sketch.n_seed))
            return scored[-1]

    from vinci_cli.rewards.registry import load_reward

    monkeypatch.setattr(subjects, "load_reward", lambda name: load_reward(Longest(), {}))
    item = find_item("construction")
    best = subjects.Responder(s, max_len=12).respond(item, 2, 5)
    plain = subjects.Responder(subjects.parse_model_subject("default@0.3"), max_len=12)
    pool = plain.draw(item.seed, 8, 5)
    assert len(scored) == 8 and len(best) == 2
    lengths = sorted((len(d) for d in pool), reverse=True)
    assert [len(d) for d in best] == lengths[:2]
    assert all(np.array_equal(d[: len(item.seed)], item.seed) for d in best)
    assert any(all(np.array_equal(b, d) for b in best[:1]) for d in pool)
