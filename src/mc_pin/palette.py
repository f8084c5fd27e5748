"""One palette for every plot mc-pin draws: the same colour for the same thing everywhere.

The colours are Okabe and Ito's colour-blind-safe set.  A calibration's
"before" (the uncalibrated, nominal model) and "after" (the calibrated model)
take the colours of the modes they belong to in the paper study: before is
``uncalibrated``, after is ``mc-pin``.
"""

from __future__ import annotations

#: One colour per calibration mode (the paper study's rows, the report's before/after).
MODES: dict[str, str] = {
    "uncalibrated": "#D55E00",  # vermillion
    "paper": "#E69F00",  # orange
    "mc-pin": "#0072B2",  # blue
    "mc-pin planned poses": "#009E73",  # bluish green
    "mc-pin random poses": "#56B4E9",  # sky blue
}

BEFORE = MODES["uncalibrated"]
AFTER = MODES["mc-pin"]
#: Measured tool points and the robot's skeleton.
MEASURED = "#000000"
SKELETON = "#3B3B3B"
#: The stated measurement noise (reference curves and bands).
NOISE = "#8C8C8C"
#: Poses left out as outliers.
OUTLIER = "#CC79A7"  # reddish purple
#: Correlation heatmaps: a diverging map, -1 blue to +1 vermillion.
CORRELATION_MAP = "RdBu_r"


def mode_colour(mode: str) -> str:
    """The colour of a mode; a mode named ``"<mode>, <detail>"`` takes its mode's colour."""
    if mode in MODES:
        return MODES[mode]
    head = mode.split(",")[0].strip()
    if head in MODES:
        return MODES[head]
    raise KeyError(f"no colour for mode {mode!r}; known: {', '.join(MODES)}")
