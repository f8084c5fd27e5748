"""Measurement layouts as they come: roll-pitch-yaw, FIGAROH's, rotation vectors, markers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial.transform import Rotation

from mc_pin.exceptions import MeasurementError
from mc_pin.measurements import read, save, write

ACTUATED = ["j1", "j2"]


def poses(count: int, seed: int = 0) -> tuple[np.ndarray, list[pin.SE3]]:
    rng = np.random.default_rng(seed)
    readings = rng.uniform(-1.0, 1.0, (count, len(ACTUATED)))
    # angles away from the roll-pitch-yaw singularity (|pitch| < pi / 2)
    placements = [pin.SE3(pin.rpy.rpyToMatrix(*rng.uniform([-3, -1.4, -3], [3, 1.4, 3])), rng.uniform(-2, 2, 3)) for _ in range(count)]
    return readings, placements


def table(path: Path, header: list[str], rows: list[list[float]]) -> Path:
    path.write_text(",".join(header) + "\n" + "".join(",".join(repr(float(v)) for v in row) + "\n" for row in rows))
    return path


@pytest.mark.parametrize("layout", ["rpy", "figaroh", "rotation_vector"])
def test_orientation_layouts_read_as_the_quaternion_file(tmp_path: Path, layout: str) -> None:
    readings, placements = poses(9)
    reference = read(write(tmp_path / "q.csv", [str(k + 2) for k in range(9)], ACTUATED, readings, placements, False), ACTUATED)
    # the other layout written by an independent conversion (scipy), no pose column
    rows = []
    for reading, placement in zip(readings, placements):
        rotation = Rotation.from_matrix(placement.rotation)
        angles = rotation.as_rotvec() if layout == "rotation_vector" else rotation.as_euler("xyz")  # extrinsic x-y-z = Rz Ry Rx
        rows.append([*placement.translation, *angles, *reading])
    names = {"rpy": ["roll", "pitch", "yaw"], "figaroh": ["phix1", "phiy1", "phiz1"], "rotation_vector": ["rx", "ry", "rz"]}[layout]
    position = ["x1", "y1", "z1"] if layout == "figaroh" else ["x", "y", "z"]
    data = read(table(tmp_path / "other.csv", position + names + ACTUATED, rows), ACTUATED)
    assert data.orientation_layout == layout
    assert data.pose_ids == reference.pose_ids  # row numbers, the header being row 1
    np.testing.assert_array_equal(data.readings, reference.readings)
    np.testing.assert_allclose(data.positions, reference.positions, atol=1e-15)
    for measured, expected in zip(data.tool_poses(), reference.tool_poses()):
        assert np.linalg.norm(pin.log3(measured.rotation @ expected.rotation.T)) < 1e-12


def test_markers_round_trip(tmp_path: Path) -> None:
    readings, placements = poses(5)
    rng = np.random.default_rng(3)
    offsets = rng.normal(0, 0.1, (3, 3))
    rows = [[*p.translation, *(c for o in offsets for c in p.act(o)), *r] for r, p in zip(readings, placements)]
    header = [f"{a}{k}" for k in range(1, 5) for a in "xyz"] + ACTUATED
    data = read(table(tmp_path / "markers.csv", header, rows), ACTUATED)
    assert data.marker_count == 4 and data.position_only and data.rows_per_pose == 12
    np.testing.assert_allclose(data.marker_positions[:, 2], [p.act(offsets[1]) for p in placements], atol=1e-15)
    again = read(save(tmp_path / "again.csv", data), ACTUATED)
    np.testing.assert_array_equal(again.marker_positions, data.marker_positions)


@pytest.mark.parametrize(
    ("header", "names"),
    [
        (["x", "y", "z", "x1", "y1", "z1"], ["'x'", "'x1'", "ambiguous"]),
        (["x", "y", "z", "qw", "qx", "qy", "qz", "roll", "pitch", "yaw"], ["'qw'", "'roll'", "two orientation layouts"]),
        (["x1", "y1", "z1", "phix1", "phiy1", "phiz1", "rx", "ry", "rz"], ["'phix1'", "'rx'", "two orientation layouts"]),
        (["x1", "y1", "z1", "x3", "y3", "z3"], ["'x2'", "numbered 1..3"]),
        (["x1", "y1", "z1", "x2", "y2"], ["'z2'", "missing"]),
        (["x", "y", "z", "roll", "pitch"], ["'yaw'", "roll, pitch, yaw"]),
    ],
)
def test_ambiguous_or_inconsistent_headers_are_refused(tmp_path: Path, header: list[str], names: list[str]) -> None:
    path = table(tmp_path / "bad.csv", header + ACTUATED, [[0.1] * (len(header) + 2)])
    with pytest.raises(MeasurementError) as caught:
        read(path, ACTUATED)
    for name in names:
        assert name in str(caught.value)
    assert str(caught.value).startswith(str(path))
