"""The studio page in headless Chromium: draw with pointer events, Vinci's turn, the gallery.

Set ``VINCI_SHOTS_DIR`` to keep the screenshots (docs/img/studio-*.png were made so).
"""

from __future__ import annotations

import os
import shutil
import signal
import tempfile
import time
from pathlib import Path

import pytest

from tests.test_report_browser import CHROMEDRIVER, CHROMIUM, FLAGS, HAVE_BROWSER
from vinci_cli.model import store as model_store

pytest.importorskip("uvicorn")
from tests.test_studio_restart import free_port, start

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(not HAVE_BROWSER, reason="needs Debian's chromium and chromium-driver"),
    pytest.mark.skipif(not model_store.default_available(),
                       reason="Vinci's turn needs the embedded default model"),
]

INK = """
const c = document.getElementById('canvas').getContext('2d');
const d = c.getImageData(0, 0, 800, 600).data;
let person = 0, vinci = 0;
for (let i = 0; i < d.length; i += 4) {
  if (d[i + 3] < 128) continue;
  if (d[i] > 150 && d[i + 1] < 90) vinci++; else if (d[i] < 60) person++;
}
return [person, vinci];
"""


@pytest.fixture
def studio(tmp_path):
    port = free_port()
    proc = start(tmp_path / "studio.sqlite", port)
    try:
        yield f"http://127.0.0.1:{port}/"
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(20)


@pytest.fixture
def driver():
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    profile = tempfile.mkdtemp(prefix="vinci-chromium-")
    opts = webdriver.ChromeOptions()
    opts.binary_location = str(CHROMIUM)
    for flag in FLAGS:
        opts.add_argument(flag)
    opts.add_argument(f"--user-data-dir={profile}")
    opts.add_argument("--window-size=1200,900")
    drv = webdriver.Chrome(service=Service(str(CHROMEDRIVER)), options=opts)
    try:
        yield drv
    finally:
        drv.quit()
        shutil.rmtree(profile, ignore_errors=True)


def _wait(fn, timeout=60.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        got = fn()
        if got:
            return got
        time.sleep(0.1)
    raise AssertionError("timed out waiting")


def test_draw_vinci_turn_reload_gallery(studio, driver, tmp_path):
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By

    shots = Path(os.environ.get("VINCI_SHOTS_DIR", tmp_path))
    driver.get(studio)
    canvas = driver.find_element(By.ID, "canvas")
    assert canvas.value_of_css_property("touch-action") == "none"
    assert driver.execute_script(INK) == [0, 0]
    # a zig-zag stroke with the mouse: pointerdown, pointermoves, pointerup
    chain = ActionChains(driver, duration=10).move_to_element_with_offset(canvas, -200, -60)
    chain.click_and_hold()
    for dx, dy in ((40, 50), (40, -50), (40, 50), (40, -50), (40, 50)):
        chain.move_by_offset(dx, dy)
    chain.release().perform()
    status = driver.find_element(By.ID, "status")
    _wait(lambda: "saved" in status.text)
    person, vinci = driver.execute_script(INK)
    assert person > 200 and vinci == 0
    rows = int(status.text.split("·")[1].split()[0])
    assert rows >= 5
    driver.find_element(By.ID, "turn").click()
    _wait(lambda: "Vinci drew" in status.text)
    person2, vinci = driver.execute_script(INK)
    assert person2 > person // 2  # Vinci may draw over some of it
    assert vinci > 50, "Vinci's strokes are not on the canvas in Vinci's colour"
    driver.save_screenshot(str(shots / "studio-turn.png"))
    sid = driver.execute_script("return sessionId")
    assert sid and f"#session={sid}" in driver.current_url

    driver.get(studio)  # a fresh page: the drawing is in the gallery
    items = _wait(lambda: driver.find_elements(By.CSS_SELECTOR, f"#gallery li[data-id='{sid}']"))
    img = items[0].find_element(By.TAG_NAME, "img")
    _wait(lambda: driver.execute_script("return arguments[0].complete && "
                                        "arguments[0].naturalWidth > 0", img))
    driver.save_screenshot(str(shots / "studio-gallery.png"))
    items[0].click()
    _wait(lambda: driver.execute_script("return sessionId") == sid)
    _wait(lambda: driver.execute_script(INK)[1] > 50)
    assert driver.execute_script("return by.filter(b => b === 'vinci').length") > 0

    # automatic turn-taking: Vinci answers once the person pauses
    canvas, status = driver.find_element(By.ID, "canvas"), driver.find_element(By.ID, "status")
    driver.find_element(By.ID, "new").click()
    driver.find_element(By.ID, "auto").click()
    chain = ActionChains(driver, duration=10).move_to_element_with_offset(canvas, 100, 100)
    chain.click_and_hold().move_by_offset(60, 0).move_by_offset(0, 60).release().perform()
    _wait(lambda: "saved" in status.text)
    assert driver.execute_script(INK)[1] == 0  # not yet: Vinci waits for the pause
    _wait(lambda: "Vinci drew" in status.text)
    assert driver.execute_script("return sessionId") != sid
    assert driver.execute_script(INK)[1] > 20


def test_torrance_item_in_the_page(studio, driver, tmp_path):
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import Select

    shots = Path(os.environ.get("VINCI_SHOTS_DIR", tmp_path))
    driver.get(studio)
    select = _wait(lambda: len(Select(driver.find_element(By.ID, "item")).options) > 3
                   and Select(driver.find_element(By.ID, "item")))
    select.select_by_value("construction")
    driver.find_element(By.ID, "start-item").click()
    status = driver.find_element(By.ID, "status")
    _wait(lambda: "session" in status.text)
    assert "egg" in driver.find_element(By.ID, "item-text").text
    grey = ("const d = document.getElementById('canvas').getContext('2d')"
            ".getImageData(0, 0, 800, 600).data; let n = 0; for (let i = 0; i < d.length; "
            "i += 4) if (d[i + 3] > 128 && Math.abs(d[i] - 138) < 30 && "
            "Math.abs(d[i + 1] - 138) < 30) n++; return n;")
    assert driver.execute_script(grey) > 100  # the item's figure, in grey
    # the network fails once: the stroke is kept and saved on the retry
    driver.execute_script("""
        const real = window.fetch; let failed = false;
        window.fetch = (url, opts) => {
          if (!failed && String(url).endsWith('/strokes')) {
            failed = true; return Promise.reject(new TypeError('network down'));
          }
          return real(url, opts);
        };""")
    canvas = driver.find_element(By.ID, "canvas")
    chain = ActionChains(driver, duration=10).move_to_element_with_offset(canvas, -40, -40)
    chain.click_and_hold()
    for dx, dy in ((20, 10), (20, 10), (20, 10), (20, 10)):
        chain.move_by_offset(dx, dy)
    chain.release().perform()
    _wait(lambda: "not saved yet (1 stroke(s) kept" in status.text, timeout=10)
    _wait(lambda: status.text.startswith("saved"))
    sid = driver.execute_script("return sessionId")
    import httpx

    stored = httpx.get(f"{studio}api/sessions/{sid}").json()["by"]
    assert stored.count("person") == 5 and stored[0] == "item"
    driver.find_element(By.ID, "score").click()
    _wait(lambda: "builds on the figure: yes" in status.text)
    driver.execute_script("window.scrollTo(0, 0)")
    driver.save_screenshot(str(shots / "studio-torrance.png"))
    driver.find_element(By.ID, "undo").click()
    _wait(lambda: "undone" in status.text)
    assert driver.execute_script(grey) > 100  # undo never takes the figure away


def test_the_page_works_through_the_token(driver, tmp_path):
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By

    token = "a-token-for-the-browser-test"
    port = free_port()
    proc = start(tmp_path / "t.sqlite", port, "--token", token, token=token)
    try:
        base = f"http://127.0.0.1:{port}/"
        driver.get(base)
        assert "token" in driver.find_element(By.TAG_NAME, "body").text  # refused
        driver.get(f"{base}?token={token}")
        canvas = driver.find_element(By.ID, "canvas")
        status = driver.find_element(By.ID, "status")
        chain = ActionChains(driver, duration=10).move_to_element_with_offset(canvas, 0, 0)
        chain.click_and_hold().move_by_offset(50, 20).move_by_offset(30, 30).release().perform()
        _wait(lambda: "saved" in status.text)
        img = _wait(lambda: driver.find_elements(By.CSS_SELECTOR, "#gallery img"))[0]
        # the thumbnail is fetched with the cookie the first visit set
        _wait(lambda: driver.execute_script("return arguments[0].complete && "
                                            "arguments[0].naturalWidth > 0", img))
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(20)
