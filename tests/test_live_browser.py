"""The live page in a real browser: Debian's chromium and chromium-driver, headless, driven by
Selenium, against ``hil demo --live`` (the bridge and the reference controller in real time).

The page, opened with the URL the demo prints (the run's token in its fragment), loads, the
plot of p_cyl moves while the demo lifts, a click on p_cyl's "open wire" makes the bench's
summary show the fault and a payload typed in makes the bench's value the page shows
(applied by the bench, read back from /bench/state); the same page without the token says
it is read-only and its buttons are off. A screenshot of the page is kept as a test artifact (``out/live/``) and is
the one in docs/live.md.

Chromium missing is a failure with a clear message, not a skip: .ci/run installs it.
"""

from __future__ import annotations

import os
import re
import shutil
import socket
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from selenium import webdriver
from selenium.common.exceptions import WebDriverException
from selenium.webdriver.chrome.service import Service
from selenium.webdriver.common.by import By

ROOT = Path(__file__).resolve().parents[1]
ARTIFACTS = ROOT / "out" / "live"
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync",
                  "--window-size=1500,1100"]


def free_tcp_pair() -> int:
    """A port P with P and P+1 both free (the WebSocket and the page)."""
    for _ in range(50):
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            p = s.getsockname()[1]
        if p >= 65535:
            continue
        with socket.socket() as s2:
            try:
                s2.bind(("127.0.0.1", p + 1))
            except OSError:
                continue
        return p
    raise RuntimeError("no two free TCP ports in a row")


def chromium(tmp_path) -> webdriver.Chrome:
    binary = shutil.which("chromium")
    driver = shutil.which("chromedriver")
    if binary is None or driver is None:
        pytest.fail("the browser test needs Debian's chromium and chromium-driver "
                    "(apt-get install chromium chromium-driver; .ci/run installs them): "
                    f"chromium {'found' if binary else 'missing'}, chromedriver "
                    f"{'found' if driver else 'missing'}")
    opts = webdriver.ChromeOptions()
    opts.binary_location = binary
    for f in CHROMIUM_FLAGS + [f"--user-data-dir={tmp_path / 'chromium-profile'}"]:
        opts.add_argument(f)
    return webdriver.Chrome(options=opts, service=Service(driver))


def wait_for(fn, timeout: float, what: str, step: float = 0.1):
    end = time.monotonic() + timeout
    last = None
    while time.monotonic() < end:
        last = fn()
        if last:
            return last
        time.sleep(step)
    raise AssertionError(f"{what}: not within {timeout:g} s (last: {last!r})")


def test_page_plots_the_lift_and_a_click_opens_the_wire(tmp_path):
    port = free_tcp_pair()
    demo = subprocess.Popen([sys.executable, "-m", "hil.cli", "demo", "--live", f"127.0.0.1:{port}",
                             # a hold long enough for a loaded machine's slow page: the
                             # clicks come while the fork is held up (the test ends it)
                             "--out", str(tmp_path / "demo"), "--hold", "120"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            # its own process group, as in a terminal, and Ctrl-C as there: a
                            # pytest started in the background (`cmd &` in a script) has SIGINT
                            # ignored, a child inherits that, and python then never raises
                            # KeyboardInterrupt (the demo ran on after Ctrl-C, CI's failure)
                            start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    # the demo's output, read as it comes: its live line has the page's URL with the token
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(demo.stdout), daemon=True)
    reader.start()
    drv = None
    try:
        drv = chromium(tmp_path)

        def page_line():
            for line in lines:
                m = re.search(r"the page at (http://\S+)", line)
                if m:
                    return m.group(1)
        url = wait_for(page_line, 60, "the demo's live line")
        assert url == f"http://127.0.0.1:{port + 1}/#token=" + url.partition("#token=")[2]
        assert len(url.partition("#token=")[2]) >= 32, url

        def page_up():
            try:
                drv.get(url)
            except WebDriverException:
                return False
            return drv.execute_script("return !!(window.hilLive && window.hilLive.info)")
        wait_for(page_up, 120, "the page at " + url, step=0.5)
        wait_for(lambda: "connected" in drv.find_element(By.ID, "conn").text, 20, "the WebSocket")
        assert drv.find_elements(By.CSS_SELECTOR, "#plot-p_cyl canvas"), "no p_cyl plot on the page"
        # the plot moves while the demo lifts: p_cyl rises above 20 bar (it is near 0 at rest;
        # the load holds ~60 bar on the forklift) and the plot's series grows
        wait_for(lambda: (drv.execute_script("return window.hilLive.last.p_cyl") or 0) > 20e5,
                 60, "p_cyl above 20 bar")
        last_t = "const s = window.hilLive.series.p_cyl; return [s[0][s[0].length - 1], Math.max(...s[1])]"
        t0, top0 = drv.execute_script(last_t)
        # the fault: a click on p_cyl's "open wire"; the bench applies it and says so
        button = drv.find_element(By.ID, "param-fault-p_cyl-open_wire")
        assert button.text == "open wire"
        assert "open wire" not in drv.find_element(By.ID, "st-faults").text
        button.click()
        time.sleep(1.0)
        t1, top1 = drv.execute_script(last_t)
        # the plotted series goes on (its newest point is later) and holds the lift (bar)
        assert t1 > t0 + 0.3 and max(top0, top1) > 20, (t0, t1, top0, top1)
        wait_for(lambda: "p_cyl: open wire" in drv.find_element(By.ID, "st-faults").text, 60,
                 "the bench summary showing p_cyl's open wire")
        wait_for(lambda: "fault-on" in (button.get_attribute("class") or ""), 10,
                 "the button showing the fault on")
        # a parameter: the payload typed into its input; the bench applies it and the page
        # shows the bench's value (read back from /bench/state)
        payload = drv.find_element(By.ID, "param-param-load-payload")
        assert float(payload.get_attribute("value")) == 920.0
        payload.clear()
        payload.send_keys("700\n")
        wait_for(lambda: drv.execute_script("return window.hilLive.params['param.load.payload']") == 700,
                 30, "the bench's payload at 700 kg")
        assert "read-only" not in drv.find_element(By.ID, "conn").text
        ARTIFACTS.mkdir(parents=True, exist_ok=True)
        drv.save_screenshot(str(ARTIFACTS / "live-page.png"))
        # the same page without the token (its URL without the fragment): it watches only
        drv.get("about:blank")
        drv.get(url.partition("#")[0])
        wait_for(lambda: "read-only" in drv.find_element(By.ID, "conn").text, 30,
                 "the page without the token saying read-only")
        assert not drv.find_element(By.ID, "param-fault-p_cyl-open_wire").is_enabled()
    finally:
        if drv is not None:
            drv.quit()
        # the open wire stops the reference controller (it detects the fault and latches its
        # commands at 0, hil.ecu.controller), so the lift never ends: stop the demo as a
        # user would, with Ctrl-C (a terminal sends it to the foreground process group: the
        # demo, its bridge and its controller); it ends them and says so in one line. If it
        # does not, the whole group is killed: the bridge and the controller hold the
        # demo's output pipe, and killing the demo alone left communicate() waiting forever
        os.killpg(demo.pid, signal.SIGINT)
        try:
            demo.wait(timeout=120)
            reader.join(30)
            out = "".join(lines)
        except subprocess.TimeoutExpired:
            os.killpg(demo.pid, signal.SIGKILL)
            demo.wait()
            reader.join(30)
            out = "".join(lines) + "\n(the demo did not end within 120 s of Ctrl-C: its process group was killed)"
    assert demo.returncode == 130 and "Traceback" not in out, out
    assert (ARTIFACTS / "live-page.png").stat().st_size > 10_000
