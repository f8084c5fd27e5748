"""The report page in a real browser: headless Chromium from the system packages (``make browser-test``).

Marked ``browser`` and left out of ``make test``.  Two pages: a simulated
MultiCraft calibration's and the validation page of a real UR10e set on its
held-out poses (``mc-pin validate --data --html``).  Each must load with no
console message at all (an uncaught error is one), its 3D view's script must
run to its end, and screenshots of the summary, the residual figure and the
3D view must show them: text on the summary, the before and after colours in
the figure, the skeleton's colour on the canvas.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from mc_pin import palette

pytestmark = pytest.mark.browser

WIDTH, HEIGHT = 1200, 1400


def chromium() -> str:
    found = shutil.which("chromium") or shutil.which("chromium-browser")
    assert found, "Chromium is not installed: run make browser-test (installs the Debian package)"
    return found


def run_chromium(page: Path, *arguments: str) -> subprocess.CompletedProcess:
    command = [chromium(), "--headless=new", "--no-sandbox", "--disable-gpu", "--hide-scrollbars", "--enable-logging=stderr", "--v=0"]
    command += [f"--window-size={WIDTH},{HEIGHT}", "--virtual-time-budget=3000", *arguments, page.resolve().as_uri()]
    return subprocess.run(command, capture_output=True, text=True, timeout=120, check=True)


def only(text: str, section: str, folder: Path) -> Path:
    """A copy of the page showing one section only (so a screenshot of the window shows it)."""
    text = text.replace("</head>", f"<style>main > section:not(#{section}) {{ display: none; }}</style></head>", 1)
    path = folder / f"only_{section}.html"
    path.write_text(text, encoding="utf-8")
    return path


def pixels_near(image: np.ndarray, colour: str, tolerance: int = 40) -> int:
    rgb = np.array([int(colour[i : i + 2], 16) for i in (1, 3, 5)])
    return int(np.sum(np.abs(image[..., :3].astype(int) - rgb).max(axis=-1) < tolerance))


def screenshot(text: str, section: str, folder: Path) -> np.ndarray:
    from PIL import Image

    target = folder / f"{section}.png"
    result = run_chromium(only(text, section, folder), f"--screenshot={target}")
    assert not console_messages(result.stderr), console_messages(result.stderr)
    return np.asarray(Image.open(target).convert("RGB"))


def console_messages(stderr: str) -> list[str]:
    return [line for line in stderr.splitlines() if ":CONSOLE" in line]


@pytest.fixture(params=["calibration", "validation"])
def shown(request) -> tuple[Path, str]:
    """(HTML file, its text) of the calibration page and of the validation page."""
    if request.param == "calibration":
        calibration = request.getfixturevalue("calibration")
        return calibration["r.html"], calibration["text"]
    pages = request.getfixturevalue("ur10e_pages")
    return pages["v.html"], pages["v.text"]


def test_page_loads_without_console_messages_and_runs_its_script(shown):
    path, _ = shown
    result = run_chromium(path, "--dump-dom")
    assert not console_messages(result.stderr), console_messages(result.stderr)
    assert re.search(r'<canvas id="view3d"[^>]*data-drawn="true"', result.stdout)
    assert 'id="summary-line"' in result.stdout and result.stdout.count("<svg") >= 3


def test_screenshots_show_summary_plot_and_3d_view(shown, tmp_path):
    _, text = shown
    summary = screenshot(text, "summary", tmp_path)
    assert pixels_near(summary, "#1f2328") > 2000  # its text
    residuals = screenshot(text, "residuals", tmp_path)
    assert pixels_near(residuals, palette.BEFORE) > 5000 and pixels_near(residuals, palette.AFTER) > 2000
    robot = screenshot(text, "robot", tmp_path)
    assert pixels_near(robot, palette.SKELETON, 25) > 500  # the skeleton drawn on the canvas
    assert pixels_near(robot, palette.AFTER, 25) > 50  # error vectors
