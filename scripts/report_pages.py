"""The HTML report's figures for the notes: page size and drawing time, and screenshots.

Runs ``mc-pin calibrate --html`` on a simulated MultiCraft data set (K poses,
the paper's row-2 noise) and, when given, on a real data set (robot file and
CSV), prints each page's size and the time to draw it, and writes full-page
screenshots with headless Chromium (``make browser-test`` installs it).

    python scripts/report_pages.py --out docs/report \\
        --real ur10e ROBOT.urdf calibration.csv
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

from mc_pin.cli import main
from mc_pin.page import page


def run(argv: list) -> None:
    try:
        main([str(a) for a in argv])
    except SystemExit as exit_info:
        if exit_info.code:
            raise


def screenshot(html: Path, png: Path, width: int = 1200, height: int = 7000) -> None:
    """A full-page screenshot: a tall window, then the blank bottom cut off."""
    from PIL import Image, ImageChops

    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    command = [browser, "--headless=new", "--no-sandbox", "--disable-gpu", "--hide-scrollbars", f"--window-size={width},{height}"]
    subprocess.run(command + [f"--screenshot={png}", html.resolve().as_uri()], check=True, capture_output=True, timeout=120)
    image = Image.open(png).convert("RGB")
    box = ImageChops.difference(image, Image.new("RGB", image.size, "white")).getbbox()
    image.crop((0, 0, width, min(height, box[3] + 24))).quantize(colors=128).save(png, optimize=True)  # small enough to commit


def calibrate(name: str, model: str, data: Path, folder: Path, out: Path) -> None:
    report, html = folder / f"{name}.json", out / f"{name}.html"
    run(["calibrate", model, data, "--out", folder / f"{name}.urdf", "--report", report, "--html", html])
    document = json.loads(report.read_text(encoding="utf-8"))
    start = time.perf_counter()
    text = page(document)
    seconds = time.perf_counter() - start
    print(f"{name}: {len(document['diagnostics']['poses']['ids'])} poses, page {len(text.encode('utf-8')) / 1024:.0f} kB, drawn in {seconds:.2f} s")
    screenshot(html, out / f"{name}.png")
    print(f"wrote {html} and {out / f'{name}.png'}")


def parse() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="Folder for the pages and screenshots.")
    parser.add_argument("--poses", type=int, default=35, help="MultiCraft poses (K).")
    parser.add_argument("--real", nargs=3, metavar=("NAME", "ROBOT", "CSV"), help="A real data set to calibrate too.")
    return parser.parse_args()


if __name__ == "__main__":
    arguments = parse()
    arguments.out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as scratch:
        folder = Path(scratch)
        data = folder / "multicraft.csv"
        run(
            [
                "simulate",
                "multicraft",
                "--out",
                data,
                "--truth",
                folder / "truth.json",
                "--poses",
                arguments.poses,
                "--seed",
                "1",
                "--noise-pos",
                "1e-4",
                "--noise-rot",
                "1.7e-4",
            ]
        )
        calibrate(f"multicraft_k{arguments.poses}", "multicraft", data, folder, arguments.out)
        if arguments.real:
            name, robot, csv = arguments.real
            calibrate(name, robot, Path(csv), folder, arguments.out)
