"""Take docs/img/ird-serve.png: `ird-serve` on a two-design joint history, in headless Chromium.

Usage: .venv/bin/python docs/scripts/ird_serve_screenshot.py [OUT.png] [--particles N --candidates N ...]
Needs Debian's chromium and chromium-driver (`make browser`) and selenium (the dev extra).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

ENVS = [{"car0": [0.0, 0.75], "car1": [-0.13, 1.0], "cone0": [0.13, 0.5], "cone1": [-0.13, 1.5]},
        {"car0": [-0.13, 0.4], "car1": [0.13, 1.2], "cone0": [0.0, 1.1], "cone1": [-0.13, 1.6]}]
WEIGHTS = [{"speed": 2.5, "control": 2.0, "lane": 1.25, "car": 1.0, "obstacle": 1.1, "fence": 2.7},
           {"speed": 4.0, "control": 1.5, "lane": 2.0, "car": 1.0, "obstacle": 3.0, "fence": 2.7}]


def main(argv: list[str]) -> None:
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    out = Path(argv[0] if argv and not argv[0].startswith("-") else "docs/img/ird-serve.png")
    extra = [a for a in argv if a != str(out)] or ["--particles", "100", "--candidates", "16"]
    tmp = Path(tempfile.mkdtemp())
    hist = tmp / "design.yaml"
    hist.write_text(yaml.safe_dump({"mode": "joint", "designs": [{"env": e, "weights": w} for e, w in zip(ENVS, WEIGHTS)]},
                                   sort_keys=False))
    port = "8731"
    proc = subprocess.Popen([sys.executable, "-c", "from hrirobust.cli.main import main; main()", "ird-serve",
                             "--history", str(hist), "--port", port, *extra], cwd=tmp)
    opts = webdriver.ChromeOptions()
    opts.binary_location = shutil.which("chromium")
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--window-size=1340,1300"):
        opts.add_argument(a)
    os.environ.setdefault("SE_OFFLINE", "true")
    drv = webdriver.Chrome(service=Service(executable_path=shutil.which("chromedriver")), options=opts)
    try:
        time.sleep(5)
        drv.get(f"http://127.0.0.1:{port}/")
        wait = WebDriverWait(drv, 1800, poll_frequency=0.5)
        wait.until(lambda d: d.find_element(By.ID, "plan").get_attribute("data-hash"))
        wait.until(lambda d: d.find_elements(By.CSS_SELECTOR, "canvas.why"))
        drv.find_element(By.ID, "play").click()  # pause mid-way through the plan
        drv.execute_script("const s = document.getElementById('time'); s.value = 600;"
                           "s.dispatchEvent(new Event('input'));")
        time.sleep(1.0)
        out.parent.mkdir(parents=True, exist_ok=True)
        drv.save_screenshot(str(out))
        print(out)
    finally:
        drv.quit()
        proc.terminate()
        proc.wait(30)
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main(sys.argv[1:])
