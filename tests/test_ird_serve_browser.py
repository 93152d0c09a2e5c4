"""ird-serve driven by a real headless Chromium (selenium, Debian's chromium and chromedriver).

The server runs as `hrirobust ird-serve` in a subprocess on a free port; the browser loads the
page, waits for the proposal's plan, moves a slider with the keyboard, sees the plan change,
types a bad weight and sees it refused, accepts, and then the history file holds one more valid
entry and the next proposal is on the page; at 1024x768 it reads the legend, the reward term by
term and the "why" panels' colours and moving cars. Skipped, saying why, where no browser is
installed (`make browser` installs one where apt-get is available).

HRIROBUST_SCREENSHOTS=DIR saves the page's screenshots there (docs/img for docs/ird.md), planned
with the full planner (`plan_iterations` 200) rather than the tests' tiny one.
"""

from __future__ import annotations

import json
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
SHOTS = os.environ.get("HRIROBUST_SCREENSHOTS")
if SHOTS:  # pictures worth looking at: the full planner, and more particles
    TINY_DESIGN_ARGS = [*TINY_DESIGN_ARGS, "--particles", "30", "--set", "plan_iterations=200"]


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
def browser(request):
    webdriver = pytest.importorskip("selenium.webdriver")
    from selenium.webdriver.chrome.service import Service

    os.environ.setdefault("SE_OFFLINE", "true")  # Selenium Manager must not look for downloads
    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                f"--window-size={getattr(request, 'param', '1400,1100')}", "--hide-scrollbars"):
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
    top = math.exp(float(slider.get_attribute("max")))  # the top of the range where plans differ
    assert math.exp(-15) <= top <= math.exp(15)
    shown = float(browser.find_element(By.ID, "n-speed").get_attribute("value"))
    assert shown == pytest.approx(top, rel=1e-3)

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
    assert h.designs[1].weights["speed"] == pytest.approx(top, rel=1e-3)
    assert h.designs[1].weights["fence"] == 2.5 and h.designs[1].weights["car"] == 1.0
    assert "Accepted" in message.text
    wait.until(lambda d: plan.get_attribute("data-hash"))  # the new proposal is planned and drawn
    assert len(browser.find_elements(By.CSS_SELECTOR, "#previous-envs canvas")) == 2


PIXELS = """
const [sel, colour, x0, y0, x1, y1] = arguments;  // canvas, "#rrggbb", a box in road units
const c = document.querySelector(sel), v = view(c, open.env), ctx = c.getContext("2d");
const want = [1, 3, 5].map((i) => parseInt(colour.slice(i, i + 2), 16));
const xa = Math.round(Math.min(v.X(x0), v.X(x1))), xb = Math.round(Math.max(v.X(x0), v.X(x1)));
const ya = Math.round(Math.min(v.Y(y0), v.Y(y1))), yb = Math.round(Math.max(v.Y(y0), v.Y(y1)));
const d = ctx.getImageData(0, 0, c.width, c.height).data;
let n = 0;
for (let y = Math.max(0, ya); y <= Math.min(c.height - 1, yb); y++)
  for (let x = Math.max(0, xa); x <= Math.min(c.width - 1, xb); x++) {
    const i = 4 * (y * c.width + x);
    if (Math.abs(d[i] - want[0]) < 12 && Math.abs(d[i + 1] - want[1]) < 12 && Math.abs(d[i + 2] - want[2]) < 12) n++;
  }
return n;
"""


def _at_time(browser, fraction):
    """Pause the animation at a fraction of the plan's time and let a frame draw it."""
    browser.execute_script("playing = false; const s = document.getElementById('time');"
                           f"s.value = {round(1000 * fraction)}; s.dispatchEvent(new Event('input'));")
    time.sleep(0.3)


@pytest.mark.parametrize("browser", ["1024,768"], indirect=True)
def test_a_designer_can_read_the_page_at_1024x768(server, browser):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys
    from selenium.webdriver.support.ui import WebDriverWait

    url, _ = server
    wait = WebDriverWait(browser, TIMEOUT, poll_frequency=0.1)
    browser.get(url)
    plan = browser.find_element(By.ID, "plan")
    wait.until(lambda d: plan.get_attribute("data-hash"))
    wait.until(lambda d: d.find_elements(By.CSS_SELECTOR, "canvas.why"))

    # the legend names everything drawn, in the drawing's colours
    items = {li.get_attribute("data-item"): li.text for li in browser.find_elements(By.CSS_SELECTOR, "#legend li")}
    assert set(items) == {"ego", "cars", "cones", "violations", "goal", "wrong", "offroad"}
    assert "other cars" in items["cars"] and "goal lane" in items["goal"] and "off-road" in items["offroad"]
    colours = browser.execute_script("return COLOURS;")
    swatch = browser.execute_script("return getComputedStyle(document.querySelector('#legend .sw.cars')).backgroundColor;")
    r, g, b = (int(colours["cars"][i:i + 2], 16) for i in (1, 3, 5))
    assert swatch == f"rgb({r}, {g}, {b})"

    # the reward term by term: signed, with shares a person can compare (they add up to 100%)
    rows = browser.find_elements(By.CSS_SELECTOR, "#terms tbody tr")
    assert [r.get_attribute("data-feature") for r in rows] == list(core.FEATURES)
    shares = [float(r.get_attribute("data-share")) for r in rows]
    assert sum(shares) == pytest.approx(1.0, abs=0.01)
    for r in rows:
        value = float(r.get_attribute("data-value"))
        cells = r.find_elements(By.TAG_NAME, "td")
        assert cells[1].text.startswith("\u2212" if value < 0 else "+" if value > 0 else "0")
        assert cells[2].text.endswith("%")
    assert float(rows[list(core.FEATURES).index("control")].get_attribute("data-value")) <= 0  # a penalty

    # the slider spans where the plan changes: its two ends plan differently
    slider = browser.find_element(By.ID, "w-speed")
    hashes = []
    for key, end in ((Keys.HOME, "min"), (Keys.END, "max")):
        slider.send_keys(key)
        target = math.exp(float(slider.get_attribute(end)))
        wait.until(lambda d, target=target: json.loads(plan.get_attribute("data-weights") or "{}").get("speed")
                   == pytest.approx(target, rel=1e-3))
        hashes.append(plan.get_attribute("data-hash"))
    assert hashes[0] != hashes[1]

    # usable at 1024x768: no sideways scrolling, the scene, the sliders and Accept in view
    width, inner, inner_h = browser.execute_script(
        "return [document.documentElement.scrollWidth, window.innerWidth, window.innerHeight];")
    assert width <= inner, (width, inner)
    for el in ("main", "weights", "accept", "why-samples"):
        box = browser.execute_script(f"return document.getElementById('{el}').getBoundingClientRect().toJSON();")
        assert box["right"] <= inner and box["top"] < inner_h, (el, box)
    accept = browser.execute_script("return document.getElementById('accept').getBoundingClientRect().bottom;")
    assert accept <= inner_h

    # the "why" panels: each sample's path in its label's colour, the other cars moving
    cards = browser.find_elements(By.CSS_SELECTOR, "#why-samples .card")
    _at_time(browser, 1.0)
    for i, card in enumerate(cards):
        colour = card.find_element(By.TAG_NAME, "canvas").get_attribute("data-colour")
        label = browser.execute_script("return getComputedStyle(arguments[0]).color;", card.find_element(By.TAG_NAME, "b"))
        r, g, b = (int(colour[j:j + 2], 16) for j in (1, 3, 5))
        assert label == f"rgb({r}, {g}, {b})"
        assert browser.execute_script(PIXELS, f"#why-samples .card:nth-child({i + 1}) canvas", colour,
                                      -0.3, -0.5, 0.3, 3.5) > 0, f"sample {i + 1} is not drawn in {colour}"
    x0, y0 = browser.execute_script("return open.env.car0;")  # the proposal's first other car, at its start
    box = (x0 - 0.02, y0 - 0.05, x0 + 0.02, y0 + 0.05)
    end = browser.execute_script(PIXELS, "canvas.why", colours["cars"], *box)
    _at_time(browser, 0.0)
    start = browser.execute_script(PIXELS, "canvas.why", colours["cars"], *box)
    assert start > 3 * max(end, 1), (start, end)  # the car was there at the start and has driven on

    # the view does not rescale between plans: the mapping from road to pixels stays put
    scale = browser.execute_script("return view(document.getElementById('main'), open.env).s;")
    slider.send_keys(Keys.HOME)
    time.sleep(1.0)
    assert browser.execute_script("return view(document.getElementById('main'), open.env).s;") == scale

    if SHOTS:  # docs/img/ird-serve.png: the whole page at 1024x768, mid-way through the plan
        os.makedirs(SHOTS, exist_ok=True)
        _at_time(browser, 0.6)
        browser.save_screenshot(os.path.join(SHOTS, "ird-serve.png"))
