"""The live view in a real browser: headless Chromium (Debian's ``chromium`` and
``chromium-driver``, driven by Selenium) watches ``cableref demo homing --real-time --ui`` run
through the real command line, sees the iteration table fill and the plot update, takes a
screenshot, presses HALT and sees the run end as ``halted`` with exit code 4; and watches
``cableref demo facade --real-time --ui`` from its first second: placeholders while it waits, the
state's text against the image's detection at the first measurement, the layout at 1024 x 768
and 1440 x 900 (text clear of other text, everything on screen), the favicon."""

from __future__ import annotations

import os
import queue
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from _records import records
from cableref.procedure.records import EndRecord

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
        def rows(d: Any) -> int:  # the rows of iterations (not the "none yet" placeholder)
            return len(d.find_elements(By.CSS_SELECTOR, "#iters tbody td:first-child:not(.wait)"))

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
    end = records(run_dir, EndRecord)
    assert len(end) == 1 and end[0].status.label == "halted"
    assert "HALT" in end[0].message


# One script, run in the page: where things are and whether text runs into text.
_LAYOUT_JS = """
const r = (e) => e.getBoundingClientRect();
const overlap = (a, b) => a.left < b.right - 0.5 && b.left < a.right - 0.5
  && a.top < b.bottom - 0.5 && b.top < a.bottom - 0.5;
const $ = (id) => document.getElementById(id);
const legend = [...document.querySelectorAll('.legend > span')].map(r);
const row = document.querySelector('#iters tbody tr');
return {
  vw: innerWidth, vh: innerHeight, scrollW: document.documentElement.scrollWidth,
  tableCut: [...document.querySelectorAll('.iterations, .status')].some(
    (e) => e.scrollWidth > e.clientWidth + 1),
  img: r($('live')).width, imgBottom: r($('live')).bottom,
  plotAngBottom: r($('plot-ang')).bottom, rowBottom: row ? r(row).bottom : 1e9,
  foundBelowLegend: legend.every((l) => r($('found')).top >= l.bottom - 0.5),
  ratioOverBar: ['p', 'a'].some((k) => overlap(r($(k + 'ratio')), r($(k + 'bar').parentElement))),
  plots: ['plot-pos', 'plot-ang'].map((id) => {
    const bb = (sel) => [...$(id).querySelectorAll(sel)].map(r);
    const xt = bb('text.xtick'), title = bb('text.xtitle'), yt = bb('text.ytick');
    let crowded = 0;
    for (let i = 0; i < yt.length; i++)
      for (let j = i + 1; j < yt.length; j++) if (overlap(yt[i], yt[j])) crowded++;
    return { titleOnTick: title.some((t) => xt.some((x) => overlap(t, x))), crowded,
      yticks: yt.length, xticks: xt.length, waiting: $(id).dataset.waiting === '1' };
  }),
};
"""

# The image as the browser shows it: its pixels of the detected corners' green (and the pattern
# axes' y, drawn only with a detection too), read with the text beside it in one go.
_DETECTION_JS = """
const img = document.getElementById('live');
if (!img.dataset.shown || !img.naturalWidth) return null;
const c = document.createElement('canvas');
c.width = img.naturalWidth; c.height = img.naturalHeight;
const ctx = c.getContext('2d'); ctx.drawImage(img, 0, 0);
const d = ctx.getImageData(0, 0, c.width, c.height).data;
let green = 0;
for (let i = 0; i < d.length; i += 4) if (d[i] < 90 && d[i + 1] > 150 && d[i + 2] < 90) green++;
return [green, document.getElementById('found').textContent];
"""


def _viewport(driver: Any, w: int, h: int) -> None:
    driver.execute_cdp_cmd(
        "Emulation.setDeviceMetricsOverride",
        {"width": w, "height": h, "deviceScaleFactor": 1, "mobile": False},
    )


def _green(jpeg: bytes) -> int:
    import cv2
    import numpy as np

    img = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
    b, g, r = (img[..., i].astype(int) for i in range(3))
    return int(np.count_nonzero((r < 90) & (g > 150) & (b < 90)))


def test_the_page_tells_the_truth_from_its_first_second(browser: Any, tmp_path: Path) -> None:
    """issue 28: placeholders while waiting; at the first measurement the state, its text and
    the image agree on the detection; the layout at 1024 x 768 and 1440 x 900."""
    import httpx

    proc = subprocess.Popen(
        [sys.executable, "-m", "cableref", "demo", "facade", "--real-time", "--ui", "--seed", "1",
         "--out", str(tmp_path / "run")],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env={**os.environ, "COLUMNS": "200"}, start_new_session=True,
    )  # fmt: skip
    lines: queue.Queue[str] = queue.Queue()
    stderr: list[str] = []
    threading.Thread(target=_lines, args=(proc.stderr, lines, stderr), daemon=True).start()
    try:
        url = None
        while url is None:
            try:
                m = re.search(r"live view: (http://\S+)", lines.get(timeout=120))
            except queue.Empty:
                pytest.fail("no live view URL within 120 s:\n" + "".join(stderr))
            url = m.group(1) if m else None
        _viewport(browser, 1024, 768)
        browser.get(url)
        wait = WebDriverWait(browser, 180, poll_frequency=0.1,
                             ignored_exceptions=(StaleElementReferenceException,))  # fmt: skip
        wait.until(lambda d: d.execute_script("return document.body.dataset.version"))

        # waiting: every panel says what it waits for (no black box, no blank plot)
        st = httpx.get(url + "api/state", timeout=10).json()
        if not st["rows"]:
            shown = browser.execute_script(
                "const w = document.getElementById('live-wait');"
                "return [w.hidden, w.textContent, getComputedStyle(w).display,"
                " [...document.querySelectorAll('svg.plot')].map(s => s.dataset.waiting"
                " + ':' + s.textContent), document.querySelector('#iters td.wait')?.textContent]"
            )
            if not shown[0]:
                assert "waiting for the camera" in shown[1] and shown[2] != "none"
            assert all(s.startswith("1:") and "waiting" in s for s in shown[3]), shown[3]
            assert "none yet" in shown[4]
            browser.save_screenshot(str(tmp_path / "waiting-1024x768.png"))

        # the first measurement window: the page's text never contradicts its image, and the
        # image served says the detection it shows (its corners drawn exactly when it says so)
        shown: list[tuple[int, str]] = []  # (green pixels, the text under the image)
        served: list[tuple[str, int]] = []  # (X-Detection-Drawn, green pixels)
        while True:
            st = httpx.get(url + "api/state", timeout=10).json()
            s = browser.execute_script(_DETECTION_JS)
            if s is not None:
                shown.append((int(s[0]), str(s[1])))
            if st["state"] == "measuring" and st["image_seq"]:
                snap = httpx.get(url + "snapshot.jpg", timeout=10)
                served.append((snap.headers["X-Detection-Drawn"], _green(snap.content)))
            if st["rows"] and len(shown) >= 5:
                break
            assert proc.poll() is None, "".join(stderr)
        for green, text in shown:
            assert not (text and green > 30), (green, text)  # "not found" over drawn corners
        assert any(green > 30 and not text for green, text in shown), shown  # found, shown
        for drawn, green in served:
            assert (drawn == "1") == (green > 30), served
        assert any(drawn == "1" for drawn, _ in served), served
        # at the first measurement: found, and the state says so
        assert st["pattern_found"] is True
        wait.until(lambda d: int(d.execute_script(
            "return document.getElementById('plot-ang').dataset.n")) >= 1)  # fmt: skip

        for w, h in ((1024, 768), (1440, 900)):
            _viewport(browser, w, h)
            time.sleep(0.3)
            lay = browser.execute_script(_LAYOUT_JS)
            browser.save_screenshot(str(tmp_path / f"live-{w}x{h}.png"))
            assert lay["vw"] == w and lay["scrollW"] <= w, lay  # nothing off to the side
            assert not lay["tableCut"], lay  # no table cut or scrolled inside its column
            assert lay["img"] >= 0.5 * w, lay  # the image keeps half the width or more
            assert lay["plotAngBottom"] <= h and lay["rowBottom"] <= h, lay  # on screen
            assert lay["foundBelowLegend"] and not lay["ratioOverBar"], lay
            for p in lay["plots"]:
                assert not p["waiting"] and p["xticks"] >= 2 and p["yticks"] >= 3, p
                assert not p["titleOnTick"] and p["crowded"] == 0, p
        icons = browser.execute_script(
            "return Promise.all(['favicon.ico', 'static/favicon.svg'].map("
            "u => fetch(u).then(r => r.status + ' ' + r.headers.get('content-type'))))"
        )
        assert icons == ["200 image/svg+xml"] * 2, icons
    finally:  # the run itself is not under test here: no need to wait for its report
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=30)
