"""The live view in a real headless browser (Debian's chromium through selenium) against
the virtual board: the page loads, its plots update at least five times a second from
the stream and status, the spectrum shows the 3rd-gear mesh at 3000 1/min (23 x 50 Hz),
and the Start button starts the controller."""

from __future__ import annotations

import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from vboard_helpers import VirtualBoardProcess


def avc(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "avc.cli", *args], capture_output=True, text=True, timeout=120)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture(scope="module")
def browser():
    from selenium import webdriver
    from selenium.webdriver.chrome.options import Options

    options = Options()
    flags = ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--window-size=1400,1200")
    for arg in flags:
        options.add_argument(arg)
    options.binary_location = "/usr/bin/chromium"
    # chromedriver on 127.0.0.1 directly: a machine without /etc/hosts has no "localhost".
    port = free_port()
    driver_process = subprocess.Popen(["/usr/bin/chromedriver", f"--port={port}"], stdout=subprocess.DEVNULL)
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.5).close()
            break
        except OSError:
            time.sleep(0.1)
    driver = webdriver.Remote(command_executor=f"http://127.0.0.1:{port}", options=options)
    yield driver
    driver.quit()
    driver_process.terminate()
    driver_process.wait(timeout=10)


def _configure(port: str, tmp_path: Path) -> None:
    from avc_sim.model import load_model
    from avc_sim.runner import MOUNTING_POINTS, build_plant, table_grid

    plant = build_plant(load_model(None), 20000.0, MOUNTING_POINTS, ("P10",))
    grid = table_grid(20000.0, 1024, [1150.0, 2300.0])
    table = tmp_path / "path.npz"
    np.savez(table, freqs_hz=grid, H=plant.secondary(grid), fs_hz=20000.0)
    bench = Path(__file__).parents[2] / "examples" / "bench.toml"
    result = avc("config", "set", "--port", port, str(bench), "--secondary", str(table))
    assert result.returncode == 0, result.stderr
    assert avc("rpm", "--port", port, "3000", "--gear", "3").returncode == 0


def test_the_live_view_updates_and_its_start_button_starts_the_controller(browser, tmp_path) -> None:
    board = VirtualBoardProcess(tmp_path / "card")
    http = free_port()
    live = None
    try:
        _configure(board.port, tmp_path)
        live = subprocess.Popen(
            [sys.executable, "-m", "avc.cli", "live", "--port", board.port, "--no-browser", "--http-port", str(http)],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        line = live.stdout.readline() if live.stdout else ""
        assert f"http://127.0.0.1:{http}/" in line, line + (live.stderr.read() if live.stderr else "")
        browser.get(f"http://127.0.0.1:{http}/")

        def js(expr: str):
            return browser.execute_script(f"const doc = Bokeh.documents[0]; return {expr};")

        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            if browser.execute_script("return window.Bokeh && Bokeh.documents.length") and js(
                "doc.get_model_by_name('spectrum').data.f.length"
            ):
                break
            time.sleep(0.2)
        first = int(js("doc.get_model_by_name('updates').data.updates[0]"))
        time.sleep(2.0)
        second = int(js("doc.get_model_by_name('updates').data.updates[0]"))
        assert second - first >= 9, (first, second)  # five a second, with a little slack
        f = np.array(js("Array.from(doc.get_model_by_name('spectrum').data.f)"))
        mpb1 = np.array(js("Array.from(doc.get_model_by_name('spectrum').data.MPB1)"))
        # The gear mesh at 1150 Hz stands out of its band (the final drive's 2nd order, 1057 Hz,
        # lies outside it); the 2048-point Welch bins are 9.8 Hz wide.
        band = (f > 1100) & (f < 1250)
        assert abs(f[band][np.argmax(mpb1[band])] - 1150.0) <= 5.0  # 1152.3 Hz is a bin centre
        assert mpb1[band].max() - np.median(mpb1[band]) > 20.0
        assert "idle" in js("doc.get_model_by_name('state').text")
        # Bokeh draws its widgets inside nested shadow roots: find the button there and click it.
        clicked = browser.execute_script(
            "function find(root) {"
            "  for (const e of root.querySelectorAll('*')) {"
            "    if (e.tagName == 'BUTTON' && e.textContent.trim() == 'Start') return e;"
            "    if (e.shadowRoot) { const b = find(e.shadowRoot); if (b) return b; }"
            "  }"
            "  return null;"
            "}"
            "const b = find(document); if (b) b.click(); return b != null;"
        )
        assert clicked
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and "running" not in js("doc.get_model_by_name('state').text"):
            time.sleep(0.2)
        state = js("doc.get_model_by_name('state').text")
        assert "running" in state, (state, browser.get_log("browser"))
        time.sleep(1.0)
        amplitude = js("doc.get_model_by_name('drive').data.amplitude[0]")
        assert amplitude > 0.1  # the controller drives P10
    finally:
        if live is not None:
            live.terminate()
            _, live_err = live.communicate(timeout=20)
            print(live_err)
        err = board.stop()
    assert "timing violations 0" in err
