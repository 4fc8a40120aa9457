"""The Torrance report opened in a real browser (headless Chromium through selenium)."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import pytest

from tests.conftest import SHARED_MODELS

CHROMIUM = Path("/usr/bin/chromium")
CHROMEDRIVER = Path("/usr/bin/chromedriver")
FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
)

HAVE_BROWSER = CHROMIUM.exists() and CHROMEDRIVER.exists()
if not HAVE_BROWSER and os.environ.get("VINCI_REQUIRE_BROWSER"):
    # CI sets this: there the browser tests must run, never skip quietly
    raise RuntimeError("VINCI_REQUIRE_BROWSER is set but /usr/bin/chromium or "
                       "/usr/bin/chromedriver is missing")

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(
        not HAVE_BROWSER,
        reason="needs Debian's chromium and chromium-driver (/usr/bin/chromium, "
        "/usr/bin/chromedriver); .ci/run installs them",
    ),
]
needs_models = pytest.mark.skipif(
    not SHARED_MODELS.is_dir(), reason=f"needs the shared models at {SHARED_MODELS}"
)


@pytest.fixture(scope="module")
def report(tmp_path_factory) -> Path:
    if not SHARED_MODELS.is_dir():
        pytest.skip(f"needs the shared models at {SHARED_MODELS}")
    """A small real run: two subjects, three items (one of each activity), one failure."""
    import torch

    from vinci_cli.creativity import bank as classify
    from vinci_cli.creativity import run as battery_run
    from vinci_cli.creativity import subjects as subj
    from vinci_cli.creativity.items import select_items
    from vinci_cli.model import store

    torch.set_num_threads(1)
    bank = classify.ClassBank.load(
        ",".join(str(SHARED_MODELS / f"{c}.gen.json") for c in ("sheep", "bird", "rabbit"))
    )
    subjects = [
        subj.parse_model_subject(f"{SHARED_MODELS / 'sheep.gen.json'}@0.3"),
        subj.parse_model_subject(str(SHARED_MODELS / "rabbit.gen.json")),
    ]
    items = select_items(
        ["construction", "completion-corner", "repeated-circles"], "B"
    )
    out = tmp_path_factory.mktemp("report")
    responders = [subj.Responder(s, max_len=50) for s in subjects]

    class Broken(subj.Responder):
        def __init__(self, base: subj.Responder) -> None:
            self.__dict__.update(base.__dict__)
            self.subject = base.subject._replace(name="broken")

        def respond(self, item, n, seed):
            raise RuntimeError("this subject always fails")

    responders.append(Broken(responders[1]))
    ref = ("sheep", store.load_model(str(SHARED_MODELS / "sheep.gen.json")))
    battery_run.run_battery(responders, items, bank, ref, str(out),
                            battery_run.BatteryConfig(responses=2, max_len=50))
    return out


@pytest.fixture(scope="module")
def driver():
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    profile = tempfile.mkdtemp(prefix="vinci-chromium-")
    opts = webdriver.ChromeOptions()
    opts.binary_location = str(CHROMIUM)
    for flag in FLAGS:
        opts.add_argument(flag)
    opts.add_argument(f"--user-data-dir={profile}")
    opts.add_argument("--window-size=1280,1600")
    drv = webdriver.Chrome(service=Service(str(CHROMEDRIVER)), options=opts)
    try:
        yield drv
    finally:
        drv.quit()
        shutil.rmtree(profile, ignore_errors=True)


@pytest.mark.shared
@needs_models
def test_every_response_renders_and_the_table_is_there(report: Path, driver) -> None:
    import json

    from selenium.webdriver.common.by import By

    doc = json.loads((report / "scores.json").read_text())
    driver.get((report / "index.html").as_uri())
    assert driver.title == "Vinci Torrance report"
    svgs = driver.find_elements(By.CSS_SELECTOR, "svg.response")
    assert len(svgs) == len(doc["responses"]) == 2 * 3 * 2
    for svg in svgs:
        size = svg.size
        assert size["width"] > 100 and size["height"] > 100
        # Each picture has the seed (red) and the response's own ink.
        paths = svg.find_elements(By.TAG_NAME, "path")
        colours = {p.get_attribute("stroke") for p in paths}
        assert "#d62728" in colours, svg.get_attribute("data-id")
    # Rendered boxes of the paths are non-empty (the browser really drew them).
    drawn = driver.execute_script(
        "return Array.from(document.querySelectorAll('svg.response path'))"
        ".filter(p => { const b = p.getBBox(); return b.width + b.height > 0; }).length"
    )
    assert drawn == len(driver.find_elements(By.CSS_SELECTOR, "svg.response path"))
    table = driver.find_element(By.ID, "subject-table")
    headers = [th.text for th in table.find_elements(By.CSS_SELECTOR, "thead th")]
    assert headers == ["Measure", "sheep@0.3", "rabbit@0.5", "broken"]
    keys = [tr.get_attribute("data-key") for tr in table.find_elements(By.CSS_SELECTOR,
                                                                        "tbody tr")]
    for key in ("fluency", "flexibility", "originality", "elaboration_strokes", "closure",
                "added_strokes", "straight_line_share", "composite"):
        assert key in keys
    assert driver.find_element(By.ID, "item-table").is_displayed()
    failures = driver.find_element(By.ID, "failures")
    assert "this subject always fails" in failures.text
    assert "3 part(s) of this run failed" in failures.text
    # No request left the page: every resource is inline.
    entries = driver.execute_script(
        "return performance.getEntriesByType('resource').map(e => e.name)"
    )
    assert entries == []
    shot = report / "screenshot.png"
    driver.save_screenshot(str(shot))
    assert shot.stat().st_size > 10_000


def test_a_hand_built_report_renders_without_models(tmp_path: Path, driver) -> None:
    """The page alone: scores from hand-built responses, no class models needed."""
    import numpy as np
    from selenium.webdriver.common.by import By

    from vinci_cli import fileio
    from vinci_cli.creativity import measures
    from vinci_cli.creativity import run as battery_run
    from vinci_cli.creativity.items import find_item
    from vinci_cli.creativity.report import render_html
    from vinci_cli.sketch.strokes import concat, polylines_to_stroke3

    items = [find_item("construction"), find_item("completion-corner")]
    scored = []
    for i, item in enumerate(items):
        for k, label in enumerate(("cat", "dog")):
            tail = polylines_to_stroke3([[(0, 0), (30 + 10 * k, 20)], [(5, 5), (-20, 40)]])
            s3 = concat(item.seed, tail)
            closure = (measures.premature_closure(s3, len(item.seed), item.gap,
                                                  measures.ScoringConfig())
                       if item.gap else None)
            scored.append(battery_run.Scored(
                "subject-a" if k == 0 else "subject-b", item.name, i, s3, len(item.seed),
                label, 0.5, np.array([0.75, 0.25]) if label == "cat" else np.array([0.2, 0.8]),
                True, measures.Validity(60.0, True, True), k == 0 or i == 1, 2 + len(item.seed),
                measures.Elaboration(1, 20.0, 2), closure, 4.0))
    pop = battery_run.population_scores(scored, ["subject-a", "subject-b"], items,
                                        ["cat", "dog"], measures.ScoringConfig())
    doc = {
        "form": "B", "seed": 0, "responses_per_item": 1, "vinci_version": "test",
        "bank": {"classes": ["cat", "dog"], "beta": 4.0, "min_margin": 0.2},
        "reference_model": None,
        "items": [{"name": i.name, "activity": i.activity, "shape": i.shape,
                   "description": i.description} for i in items],
        "subjects": [{"name": n, **pop["subjects"][n]} for n in ("subject-a", "subject-b")],
        "responses": pop["responses"], "failures": [],
    }
    page = fileio.write_text(tmp_path / "index.html", render_html(doc))
    driver.get(page.as_uri())
    svgs = driver.find_elements(By.CSS_SELECTOR, "svg.response")
    assert len(svgs) == 4 and all(svg.size["width"] > 100 for svg in svgs)
    assert len(driver.find_elements(By.CSS_SELECTOR, ".card.invalid")) == 1
    assert not driver.find_elements(By.ID, "failures")
    rows = driver.find_elements(By.CSS_SELECTOR, "#subject-table tbody tr")
    fluency = next(r for r in rows if r.get_attribute("data-key") == "fluency")
    assert [td.text for td in fluency.find_elements(By.TAG_NAME, "td")] == ["2", "1"]
