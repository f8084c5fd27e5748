"""The HTML calibration report: one self-contained page drawn from REPORT.json."""

from .render import page

__all__ = ["page"]
