"""The live view in a real browser: headless Chromium (Debian's ``chromium`` and
``chromium-driver``, driven by Selenium) watches ``cableref demo homing --real-time --ui`` run
through the real command line, sees the iteration table fill and the plot update, takes a
screenshot, presses HALT and sees the run end as ``halted`` with exit code 4."""

from __future__ import annotations

import json
import os
import queue
import re
import shutil
import signal
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
CHROMEDRIVER = shutil.which("chromedriver") or "/usr/bin/chromedriver"

if not (os.path.exists(CHROMIUM) and os.path.exists(CHROMEDRIVER)):
    pytest.skip(
        "no Chromium here: the browser test needs Debian's chromium and chromium-driver "
        "(apt-get install -y chromium chromium-driver)",
        allow_module_level=True,
    )
webdriver = pytest.importorskip("selenium.webdriver", reason="the browser test needs selenium")
from selenium.common.exceptions import StaleElementReferenceException  # noqa: E402
from selenium.webdriver.common.by import By  # noqa: E402
from selenium.webdriver.support.ui import WebDriverWait  # noqa: E402

pytestmark = [pytest.mark.browser, pytest.mark.cli, pytest.mark.slow]


@pytest.fixture
def browser() -> Iterator[Any]:
    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    # the page holds an endless MJPEG image: do not wait for its "load"
    opts.page_load_strategy = "eager"
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--window-size=1400,1250"):
        opts.add_argument(arg)
    service = webdriver.ChromeService(executable_path=CHROMEDRIVER)
    driver = webdriver.Chrome(options=opts, service=service)
    try:
        yield driver
    finally:
        driver.quit()


def _lines(stream: Any, out: queue.Queue[str], keep: list[str]) -> None:
    for line in iter(stream.readline, ""):
        keep.append(line)
        out.put(line)


def test_the_page_follows_the_run_and_halt_ends_it(browser: Any, tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    cmd = [
        sys.executable,
        "-m",
        "cableref",
        "demo",
        "homing",
        "--real-time",
        "--ui",
        "--ui-port",
        "0",
        "--seed",
        "3",
        # far off and slow to converge, so that HALT comes before convergence
        "--drift-mm",
        "4,-3,-25",
        "--drift-deg",
        "0.5,-0.4,0.6",
        "--out",
        str(run_dir),
    ]
    proc = subprocess.Popen(
        cmd,
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "COLUMNS": "200"},
        start_new_session=True,
    )
    lines: queue.Queue[str] = queue.Queue()
    stderr: list[str] = []
    threading.Thread(target=_lines, args=(proc.stderr, lines, stderr), daemon=True).start()
    try:
        url = None
        while url is None:
            try:
                line = lines.get(timeout=120)
            except queue.Empty:
                pytest.fail("no live view URL within 120 s:\n" + "".join(stderr))
            m = re.search(r"live view: (http://\S+)", line)
            url = m.group(1) if m else None
        assert url.startswith("http://127.0.0.1:")

        browser.get(url)
        # The page redraws the plots and the table by replacing elements: an element found a
        # moment ago can be gone, so the waits ignore stale references and reads go through JS.
        wait = WebDriverWait(
            browser,
            180,
            poll_frequency=0.25,
            ignored_exceptions=(StaleElementReferenceException,),
        )
        try:
            wait.until(lambda d: d.find_element(By.ID, "conn").text.startswith("connected"))
        except Exception:
            conn = browser.find_element(By.ID, "conn").text
            pytest.fail(f"the page did not connect ({conn!r}); stderr:\n" + "".join(stderr))

        # the table fills and the plots follow it, iteration by iteration
        def rows(d: Any) -> int:
            return len(d.find_elements(By.CSS_SELECTOR, "#iters tbody tr"))

        def plotted(d: Any) -> int:
            return int(
                d.execute_script("return document.getElementById('plot-pos').dataset.n || 0")
            )

        def polylines(d: Any, plot: str) -> list[str]:
            return list(
                d.execute_script(
                    "return [...document.querySelectorAll(arguments[0] + ' polyline')]"
                    ".map(p => p.getAttribute('points') || '')",
                    f"#{plot}",
                )
            )

        wait.until(lambda d: rows(d) >= 1)
        first = plotted(browser)
        assert first >= 1
        wait.until(lambda d: plotted(d) > first and rows(d) >= 2)
        n_plot = plotted(browser)
        assert n_plot >= 2
        lines_pos = polylines(browser, "plot-pos")
        assert len(lines_pos) == 3
        assert len(lines_pos[0].split()) >= 2
        assert polylines(browser, "plot-ang")
        state = str(browser.execute_script("return document.getElementById('state').textContent"))
        state = state.strip().lower()
        assert state in {"measuring", "deciding", "moving", "settling"}
        # the camera image came through the MJPEG endpoint
        wait.until(
            lambda d: d.execute_script(
                "const i = document.getElementById('live'); return i.complete && i.naturalWidth"
            )
        )
        shot = tmp_path / "live-view.png"
        browser.save_screenshot(str(shot))
        assert shot.stat().st_size > 10_000
        if os.environ.get("CABLEREF_UPDATE_SCREENSHOT"):
            shutil.copy(shot, ROOT / "docs" / "live-view.png")

        browser.find_element(By.ID, "halt").click()
        wait.until(lambda d: "halted" in d.find_element(By.ID, "state").text.lower())
        assert proc.wait(timeout=120) == 4
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGTERM)
            proc.wait(timeout=30)
    out = proc.stdout.read() if proc.stdout else ""
    assert "halted" in out or "halted" in "".join(stderr)
    records = [json.loads(line) for line in (run_dir / "log.jsonl").read_text().splitlines()]
    end = [r for r in records if r["event"] == "end"]
    assert len(end) == 1 and end[0]["status"] == "halted"
    assert "HALT" in end[0]["message"]
