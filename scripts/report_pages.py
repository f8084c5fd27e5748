"""The HTML report's figures for the notes: page sizes and drawing times, and screenshots.

Runs ``mc-pin calibrate --html`` on a simulated MultiCraft data set (K poses,
the paper's row-2 noise, not stated to the fit) and, when given, on a real data
set (robot file, CSV, tool): once on all its poses, and once on two thirds
of them followed by ``mc-pin validate --data --html`` on the other third
(every third pose held out).  Prints each page's size and the time to draw
it, and writes full-page screenshots with headless Chromium (``make
browser-test`` installs it).

    python scripts/report_pages.py --out docs/report \\
        --real ur10e ROBOT.urdf calibration.csv --tool tool0
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from mc_pin.cli import main
from mc_pin.measurements import read, save
from mc_pin.page import page
from mc_pin.robots import load_robot

#: Every HOLD_OUT-th pose of the real set is held out for the validation page.
HOLD_OUT = 3


def run(argv: list) -> None:
    try:
        main([str(a) for a in argv])
    except SystemExit as exit_info:
        if exit_info.code:
            raise


def screenshot(html: Path, png: Path, width: int = 1200, height: int = 7000) -> None:
    """A full-page screenshot: a tall window, then the blank bottom cut off; 256 colours (octree keeps small swatches)."""
    from PIL import Image, ImageChops

    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    command = [browser, "--headless=new", "--no-sandbox", "--disable-gpu", "--hide-scrollbars", f"--window-size={width},{height}"]
    subprocess.run(command + [f"--screenshot={png}", html.resolve().as_uri()], check=True, capture_output=True, timeout=120)
    image = Image.open(png).convert("RGB")
    box = ImageChops.difference(image, Image.new("RGB", image.size, "white")).getbbox()
    cropped = image.crop((0, 0, width, min(height, box[3] + 24)))
    cropped.quantize(colors=256, method=Image.Quantize.FASTOCTREE).save(png, optimize=True)  # small enough to commit


def redraw(name: str, document_path: Path, html: Path, out: Path) -> None:
    """Draw the page again from its saved document (timed alone), print the figures, take the screenshot."""
    document = json.loads(document_path.read_text(encoding="utf-8"))
    start = time.perf_counter()
    text = page(document)
    seconds = time.perf_counter() - start
    poses = len(document["diagnostics"]["poses"]["ids"])
    print(f"{name}: {poses} poses, page {len(text.encode('utf-8')) / 1024:.0f} kB, drawn in {seconds:.2f} s")
    screenshot(html, out / f"{name}.png")
    print(f"wrote {html} and {out / f'{name}.png'} ({(out / f'{name}.png').stat().st_size / 1024:.0f} kB)")


def calibrate(name: str, model: str, data: Path, folder: Path, out: Path, *options: str) -> Path:
    """``mc-pin calibrate --report --html``; the calibrated URDF."""
    report, html, urdf = folder / f"{name}.json", out / f"{name}.html", folder / f"{name}.urdf"
    run(["calibrate", model, data, "--out", urdf, "--report", report, "--html", html, *options])
    redraw(name, report, html, out)
    return urdf


def validation(name: str, model: str, data: Path, tool: str | None, folder: Path, out: Path) -> None:
    """Calibrate on all poses but every HOLD_OUT-th, validate on those (``mc-pin validate --data --html``)."""
    mech = load_robot(model, tool)
    measurements = read(data, [j.name for j in mech.actuated], ignored=list(mech.ignored))
    held = np.arange(len(measurements)) % HOLD_OUT == HOLD_OUT - 1
    train_csv = save(folder / f"{name}_train.csv", measurements.subset(~held))
    held_csv = save(folder / f"{name}_held_out.csv", measurements.subset(held))
    tool_options = ["--tool", tool] if tool else []
    urdf = folder / f"{name}_train.urdf"
    run(["calibrate", model, train_csv, "--out", urdf, *tool_options])
    document, html = folder / f"{name}_validation.json", out / f"{name}_validation.html"
    run(["validate", model, urdf, "--data", held_csv, "--training", train_csv, *tool_options, "--json", document, "--html", html])
    redraw(f"{name}_validation", document, html, out)


def parse() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="Folder for the pages and screenshots.")
    parser.add_argument("--poses", type=int, default=35, help="MultiCraft poses (K).")
    parser.add_argument("--real", nargs=3, metavar=("NAME", "ROBOT", "CSV"), help="A real data set to calibrate and validate too.")
    parser.add_argument("--tool", help="The real robot's tool frame.")
    return parser.parse_args()


if __name__ == "__main__":
    arguments = parse()
    arguments.out.mkdir(parents=True, exist_ok=True)
    noise = ["--noise-pos", "1e-4", "--noise-rot", "1.7e-4"]
    with tempfile.TemporaryDirectory() as scratch:
        folder = Path(scratch)
        data = folder / "multicraft.csv"
        run(["simulate", "multicraft", "--out", data, "--truth", folder / "truth.json", "--poses", arguments.poses, "--seed", "1", *noise])
        calibrate(f"multicraft_k{arguments.poses}", "multicraft", data, folder, arguments.out)
        if arguments.real:
            name, robot, csv = arguments.real
            calibrate(name, robot, Path(csv), folder, arguments.out, *(["--tool", arguments.tool] if arguments.tool else []))
            validation(name, robot, Path(csv), arguments.tool, folder, arguments.out)
