"""ird-serve driven by a real headless Chromium (selenium, Debian's chromium and chromedriver).

The server runs as `hrirobust ird-serve` in a subprocess on a free port; the browser loads the
page, waits for the proposal's plan, moves a slider with the keyboard, sees the plan change,
types a bad weight and sees it refused, accepts, and then the history file holds one more valid
entry and the next proposal is on the page. Skipped, saying why, where no browser is installed
(`make browser` installs one where apt-get is available).
"""

from __future__ import annotations

import math
import os
import select
import shutil
import subprocess
import sys
import time

import pytest
import yaml
from helpers import TINY_DESIGN, design_args

from hrirobust.envs.driving import core
from hrirobust.ird.history import load_history

CHROMIUM = next((p for p in map(shutil.which, ("chromium", "chromium-browser", "google-chrome")) if p), None)
DRIVER = shutil.which("chromedriver")
pytestmark = pytest.mark.skipif(
    CHROMIUM is None or DRIVER is None,
    reason="no headless browser here: chromium and chromedriver are not on PATH "
           "(`make browser` installs Debian's chromium and chromium-driver where apt-get is available)")

ENV = {"car0": [0.0, 0.75], "car1": [-0.13, 1.0], "cone0": [0.13, 0.5], "cone1": [-0.13, 1.5]}
TINY_DESIGN_ARGS = design_args(TINY_DESIGN)
TIMEOUT = 180.0


def _read_url(proc: subprocess.Popen, timeout: float) -> str:
    deadline = time.monotonic() + timeout
    seen = []
    while time.monotonic() < deadline:
        ready, _, _ = select.select([proc.stdout], [], [], 0.5)
        if ready:
            line = proc.stdout.readline()
            if not line:
                break
            seen.append(line)
            if line.startswith("ird-serve: http://"):
                return line.split(": ", 1)[1].strip()
        if proc.poll() is not None:
            break
    raise AssertionError(f"ird-serve did not print its URL: {''.join(seen)}{proc.stderr.read() if proc.poll() is not None else ''}")


@pytest.fixture
def server(tmp_path):
    hist = tmp_path / "design.yaml"
    hist.write_text(yaml.safe_dump({"mode": "joint", "designs": [{"env": ENV, "weights": dict(core.TRUE_WEIGHTS)}]},
                                   sort_keys=False))
    env = {**os.environ, "HRIROBUST_NO_COMPILE": "1", "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen([sys.executable, "-c", "from hrirobust.cli.main import main; main()", "ird-serve",
                             "--history", str(hist), "--port", "0", *TINY_DESIGN_ARGS], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, cwd=tmp_path)
    try:
        yield _read_url(proc, TIMEOUT), hist
    finally:
        proc.terminate()
        try:
            proc.wait(15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


@pytest.fixture
def browser():
    webdriver = pytest.importorskip("selenium.webdriver")
    from selenium.webdriver.chrome.service import Service

    os.environ.setdefault("SE_OFFLINE", "true")  # Selenium Manager must not look for downloads
    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                "--window-size=1400,1100"):
        opts.add_argument(arg)
    drv = webdriver.Chrome(service=Service(executable_path=DRIVER), options=opts)
    try:
        yield drv
    finally:
        drv.quit()


def test_slider_replans_and_accept_appends_to_the_history(server, browser):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys
    from selenium.webdriver.support.ui import WebDriverWait

    url, hist = server
    wait = WebDriverWait(browser, TIMEOUT, poll_frequency=0.1)
    browser.get(url)
    plan = browser.find_element(By.ID, "plan")
    first = wait.until(lambda d: plan.get_attribute("data-hash"))
    r0 = int(browser.find_element(By.ID, "round").get_attribute("data-round"))
    assert browser.find_element(By.TAG_NAME, "body").get_attribute("data-phase") == "waiting"
    assert len(browser.find_elements(By.CSS_SELECTOR, "#previous-envs canvas")) == 1  # joint: design 1

    slider = browser.find_element(By.ID, "w-speed")
    slider.send_keys(Keys.END)  # the speed weight to the top of its range, as a drag would
    second = wait.until(lambda d: (h := plan.get_attribute("data-hash")) != first and h)
    assert second != first
    shown = float(browser.find_element(By.ID, "n-speed").get_attribute("value"))
    assert shown == pytest.approx(math.exp(15), rel=1e-3)

    field = browser.find_element(By.ID, "n-fence")  # a bad weight is refused on the page
    field.clear()
    field.send_keys("-3", Keys.TAB)
    message = browser.find_element(By.ID, "message")
    wait.until(lambda d: message.get_attribute("data-kind") == "error" and "positive" in message.text)
    assert not browser.find_element(By.ID, "accept").is_enabled()  # no Accept of a weight the file refuses
    field.clear()
    field.send_keys("2.5", Keys.TAB)
    wait.until(lambda d: message.get_attribute("data-kind") != "error")
    assert browser.find_element(By.ID, "accept").is_enabled()
    assert len(load_history(hist).designs) == 1

    uses = wait.until(lambda d: d.find_elements(By.CSS_SELECTOR, "button.use"))  # the "why" samples
    assert all(u.is_enabled() for u in uses)
    # click Accept and look at the samples' "use these weights" buttons in one go (page JS): while
    # the answer is sent and the next proposal computed they are off
    disabled = browser.execute_script("document.getElementById('accept').click();"
                                      "return [...document.querySelectorAll('button.use')].map((b) => b.disabled);")
    assert disabled and all(disabled), disabled
    wait.until(lambda d: d.find_element(By.ID, "round").get_attribute("data-round") == str(r0 + 1)
               and d.find_element(By.TAG_NAME, "body").get_attribute("data-phase") == "waiting")
    h = load_history(hist)
    assert len(h.designs) == 2
    assert h.designs[1].weights["speed"] == pytest.approx(math.exp(15), rel=1e-3)
    assert h.designs[1].weights["fence"] == 2.5 and h.designs[1].weights["car"] == 1.0
    assert "Accepted" in message.text
    wait.until(lambda d: plan.get_attribute("data-hash"))  # the new proposal is planned and drawn
    assert len(browser.find_elements(By.CSS_SELECTOR, "#previous-envs canvas")) == 2
