"""Measurement CSV files: round trips and every rejection, with its place."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mc_pin import measurements
from mc_pin.exceptions import McPinError, MeasurementError, OutputError
from mc_pin.measurements import Measurements, check_enough, read, save, write

ACTUATED = ["leg1_length", "leg2_length", "wrist"]

HEADER = "pose,leg1_length,leg2_length,wrist,x,y,z,qw,qx,qy,qz"
ROW1 = "p1,0.91,1.02,0.5,0.1,0.2,1.3,1,0,0,0"
ROW2 = "p2,0.93,1.01,-0.5,0.2,-0.1,1.2,0.7071067811865476,0.7071067811865476,0,0"


def csv_file(tmp_path: Path, *lines: str, name: str = "data.csv") -> Path:
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def random_poses(count: int, seed: int = 0) -> list[pin.SE3]:
    rng = np.random.default_rng(seed)
    poses = []
    for _ in range(count):
        quaternion = rng.normal(size=4)
        quaternion /= np.linalg.norm(quaternion)
        rotation = pin.Quaternion(*quaternion).toRotationMatrix()  # w, x, y, z
        poses.append(pin.SE3(rotation, rng.uniform(-2.0, 2.0, 3)))
    return poses


def rejected(path: Path, *places: str, actuated: list[str] = ACTUATED, **kwargs) -> MeasurementError:
    """Read ``path`` expecting a MeasurementError whose message names the file and each place."""
    with pytest.raises(MeasurementError) as caught:
        read(path, actuated, **kwargs)
    message = str(caught.value)
    assert str(path) in message
    assert caught.value.where.startswith(str(path))
    for place in places:
        assert place in message, f"{place!r} not in {message!r}"
    return caught.value


# ------------------------------------------------------------------ round trips


@pytest.mark.parametrize("position_only", [False, True])
def test_round_trip(tmp_path: Path, position_only: bool) -> None:
    rng = np.random.default_rng(1)
    count = 7
    readings = rng.normal(size=(count, len(ACTUATED))) * [1.0, 1.0, 1e-9]
    poses = random_poses(count)
    sd_pos = rng.uniform(1e-6, 1e-3, count)
    sd_rot = None if position_only else rng.uniform(1e-6, 1e-3, count)
    ids = [f"pose {k}" for k in range(count - 3)] + ["with,comma", 'with"quote', "naïve ünïcödé"]
    path = write(tmp_path / "out.csv", ids, ACTUATED, readings, poses, position_only, sd_pos, sd_rot)
    data = read(path, ACTUATED)
    assert data.source == str(path)
    assert data.pose_ids == ids
    assert len(data) == count
    assert data.position_only is position_only
    assert np.array_equal(data.readings, readings)
    assert np.array_equal(data.positions, np.array([p.translation for p in poses]))
    assert np.array_equal(data.sd_pos, sd_pos)
    if position_only:
        assert data.quaternions is None and data.sd_rot is None
        assert data.rows_per_pose == 3
    else:
        assert np.array_equal(data.sd_rot, sd_rot)
        assert data.rows_per_pose == 6
        for expected, measured in zip(poses, data.tool_poses()):
            assert np.allclose(expected.rotation, measured.rotation, atol=1e-15)
        assert np.allclose(np.linalg.norm(data.quaternions, axis=1), 1.0, atol=1e-15)
    for expected, measured in zip(poses, data.tool_poses()):
        assert np.array_equal(expected.translation, measured.translation)
    # Written again, the file is the same byte for byte.
    again = save(tmp_path / "again.csv", data)
    assert again.read_bytes() == path.read_bytes()


def test_round_trip_readings_in_another_order(tmp_path: Path) -> None:
    path = csv_file(tmp_path, "z,x,wrist,pose,y,leg2_length,leg1_length", "1.0,2.0,3.0,a,4.0,5.0,6.0")
    data = read(path, ACTUATED)
    assert data.readings.tolist() == [[6.0, 5.0, 3.0]]
    assert data.positions.tolist() == [[2.0, 4.0, 1.0]]
    assert data.position_only
    assert data.tool_poses()[0].rotation.tolist() == np.eye(3).tolist()


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    st.lists(
        st.text(min_size=1, max_size=8).map(str.strip).filter(lambda p: p and not any(c in p for c in "\r\n\x00")),
        min_size=1,
        max_size=5,
        unique=True,
    ),
    st.data(),
)
def test_round_trip_exact_for_any_finite_numbers(tmp_path: Path, ids: list[str], data) -> None:
    count = len(ids)
    finite = st.floats(allow_nan=False, allow_infinity=False)
    readings = np.array(data.draw(st.lists(st.lists(finite, min_size=2, max_size=2), min_size=count, max_size=count)))
    positions = data.draw(
        st.lists(st.lists(st.floats(-50.0, 50.0), min_size=3, max_size=3), min_size=count, max_size=count)
    )
    poses = [pin.SE3(np.eye(3), np.array(p)) for p in positions]
    path = write(tmp_path / "prop.csv", ids, ["a", "b"], readings, poses, position_only=True)
    result = read(path, ["a", "b"])
    assert result.pose_ids == ids
    assert np.array_equal(result.readings, readings)
    assert np.array_equal(result.positions, np.array(positions))


def test_bom_spaces_and_blank_lines_are_accepted(tmp_path: Path) -> None:
    path = tmp_path / "bom.csv"
    text = " pose , leg1_length,leg2_length,wrist,x,y,z\r\n\r\n p1 , 1.0 ,2,3e-1,0.1,.2,-1.\r\n,,,,,,\r\n"
    path.write_bytes(b"\xef\xbb\xbf" + text.encode("utf-8"))
    data = read(path, ACTUATED)
    assert data.pose_ids == ["p1"]
    assert data.readings.tolist() == [[1.0, 2.0, 0.3]]
    assert data.positions.tolist() == [[0.1, 0.2, -1.0]]


def test_quaternion_within_tolerance_is_normalised(tmp_path: Path) -> None:
    path = csv_file(tmp_path, HEADER, "p1,0.91,1.02,0.5,0.1,0.2,1.3,1.0000005,0,0,0")
    data = read(path, ACTUATED)
    assert data.quaternions[0].tolist() == [1.0, 0.0, 0.0, 0.0]


def test_measurements_subset_and_length(tmp_path: Path) -> None:
    path = csv_file(tmp_path, HEADER + ",sd_pos,sd_rot", ROW1 + ",1e-4,1e-3", ROW2 + ",2e-4,2e-3")
    data = read(path, ACTUATED)
    assert len(data) == 2 and not data.position_only
    second = data.subset([1])
    assert second.pose_ids == ["p2"] and len(second) == 1
    assert second.sd_pos.tolist() == [2e-4] and second.sd_rot.tolist() == [2e-3]
    assert np.array_equal(second.readings, data.readings[1:])
    swapped = data.subset(np.array([True, False]))
    assert swapped.pose_ids == ["p1"]
    pose = data.tool_poses()[1]
    assert np.allclose(pose.rotation, pin.rpy.rpyToMatrix(np.pi / 2, 0.0, 0.0))
    assert np.allclose(pose.translation, [0.2, -0.1, 1.2])


def test_arm_joint_columns_need_the_option(tmp_path: Path) -> None:
    path = csv_file(tmp_path, "pose,leg1_length,theta1,x,y,z", "a,1,0.25,0,0,1")
    rejected(path, "column 'theta1'", "unknown column", actuated=["leg1_length"])
    data = read(path, ["leg1_length"], arm_joints=["theta1", "leg1_length"])
    assert data.arm_joints == ["theta1"] and data.arm_values.tolist() == [[0.25]]
    out = write(
        tmp_path / "arm.csv", data.pose_ids, data.actuated, data.readings, data.tool_poses(), True,
        arm_joints=data.arm_joints, arm_values=data.arm_values,
    )
    assert read(out, ["leg1_length"], arm_joints=["theta1"]).arm_values.tolist() == [[0.25]]
    bare = csv_file(tmp_path, "pose,leg1_length,x,y,z", "a,1,0,0,1", name="bare.csv")
    assert read(bare, ["leg1_length"], arm_joints=["theta1"]).arm_values is None
    rejected(path, "column 'theta2'", "all or none", actuated=["leg1_length"], arm_joints=["theta1", "theta2"])


# --------------------------------------------------------------- rejections


def test_missing_actuated_column(tmp_path: Path) -> None:
    path = csv_file(tmp_path, "pose,leg1_length,wrist,x,y,z", "p1,1,2,0,0,1")
    rejected(path, "column 'leg2_length'", "missing column")


def test_missing_position_column(tmp_path: Path) -> None:
    path = csv_file(tmp_path, "pose,leg1_length,leg2_length,wrist,x,z", "p1,1,2,3,0,1")
    rejected(path, "column 'y'", "missing column")


def test_without_pose_column_poses_are_row_numbers(tmp_path: Path) -> None:
    path = csv_file(tmp_path, "leg1_length,leg2_length,wrist,x,y,z", "1,2,3,0,0,1", "4,5,6,0,0,2")
    data = read(path, ACTUATED)
    assert data.pose_ids == ["2", "3"]
    assert data.readings[1].tolist() == [4.0, 5.0, 6.0]


def test_unknown_column(tmp_path: Path) -> None:
    path = csv_file(tmp_path, HEADER + ",leg3_lenght", ROW1 + ",1.0")
    rejected(path, "column 'leg3_lenght'", "unknown column")


def test_semicolon_separated_file(tmp_path: Path) -> None:
    path = csv_file(tmp_path, HEADER.replace(",", ";"), ROW1.replace(",", ";"))
    error = rejected(path, "column", "unknown column")
    assert "comma-separated" in error.hint


def test_duplicate_column(tmp_path: Path) -> None:
    path = csv_file(tmp_path, HEADER + ",x", ROW1 + ",0.1")
    rejected(path, "column 'x'", "duplicate column")


def test_partial_quaternion(tmp_path: Path) -> None:
    path = csv_file(tmp_path, "pose,leg1_length,leg2_length,wrist,x,y,z,qw,qy,qz", "p1,1,1,0,0,0,1,1,0,0")
    rejected(path, "column 'qx'", "must be all of qw, qx, qy, qz")


def test_sd_rot_without_quaternions(tmp_path: Path) -> None:
    path = csv_file(tmp_path, "pose,leg1_length,leg2_length,wrist,x,y,z,sd_rot", "p1,1,1,0,0,0,1,0.001")
    rejected(path, "column 'sd_rot'", "quaternion")


@pytest.mark.parametrize(
    ("cell", "what"),
    [("abc", "not a number"), ("0,5", "cells"), ("1 mm", "not a number"), ("0x10", "not a number"),
     ("1_000", "not a number"), ("", "blank cell"), ("   ", "blank cell"), ("nan", "not a finite number"),
     ("NaN", "not a finite number"), ("inf", "not a finite number"), ("-Infinity", "not a finite number"),
     ("1e999", "not a finite number")],
)
def test_bad_cell(tmp_path: Path, cell: str, what: str) -> None:
    path = csv_file(tmp_path, HEADER, ROW1, f"p2,0.93,{cell},-0.5,0.2,-0.1,1.2,1,0,0,0")
    places = ["row 3"] if what == "cells" else ["row 3", "column 'leg2_length'"]
    rejected(path, *places, what)


def test_bad_cell_in_a_position_column(tmp_path: Path) -> None:
    path = csv_file(tmp_path, HEADER, ROW1, "p2,0.93,1.01,-0.5,0.2,nan,1.2,1,0,0,0")
    rejected(path, "row 3", "column 'y'", "not a finite number")


def test_wrong_number_of_cells(tmp_path: Path) -> None:
    path = csv_file(tmp_path, HEADER, ROW1 + ",7")
    rejected(path, "row 2", "12 cells", "11 columns")


def test_quaternion_norm_off(tmp_path: Path) -> None:
    path = csv_file(tmp_path, HEADER, ROW1, "p2,0.93,1.01,-0.5,0.2,-0.1,1.2,1.00001,0,0,0")
    rejected(path, "row 3", "column 'qw'", "norm 1.00001")


@pytest.mark.parametrize("cut", ["0.", "0.70", "0"])
def test_truncated_last_row(tmp_path: Path, cut: str) -> None:
    """A file cut inside its last value (no line end, fewer digits than every other row) is refused at that row."""
    half = "0.7071067811865476"
    rows = [f"p{i},0.9{i}1,1.0{i}2,0.5{i}3,0.1{i}4,0.2{i}5,1.3{i}6,{half},0,0,{half}" for i in range(3)]
    path = tmp_path / "cut.csv"
    path.write_text("\n".join([HEADER, *rows, f"p3,0.931,1.032,0.533,0.134,0.235,1.336,{half},0,0,{cut}"]), encoding="utf-8")
    with pytest.raises(MeasurementError, match=r"cut.csv:row 5, column 'qz'.*looks truncated"):
        read(path, ACTUATED)
    path.write_text(path.read_text(encoding="utf-8")[: -len(cut)] + half, encoding="utf-8")
    assert len(read(path, ACTUATED)) == 4  # the intact row, still without a final line end


def test_short_numbers_without_a_final_line_end_are_read(tmp_path: Path) -> None:
    """Rows written with short numbers throughout, and no final line end, are data, not a truncation."""
    path = tmp_path / "short.csv"
    path.write_text("\n".join([HEADER, ROW1, ROW1.replace("p1", "p2"), ROW1.replace("p1", "p3")]), encoding="utf-8")
    assert len(read(path, ACTUATED)) == 3


def test_duplicate_pose_id(tmp_path: Path) -> None:
    path = csv_file(tmp_path, HEADER, ROW1, ROW2, ROW1.replace("0.91", "0.92"))
    rejected(path, "row 4", "column 'pose'", "duplicate pose id 'p1'", "first in row 2")


def test_blank_pose_id(tmp_path: Path) -> None:
    path = csv_file(tmp_path, HEADER, ROW1, " " + ROW2[2:])
    rejected(path, "row 3", "column 'pose'", "blank pose id")


def test_empty_file(tmp_path: Path) -> None:
    path = tmp_path / "empty.csv"
    path.write_bytes(b"")
    rejected(path, "empty file")
    path.write_text("\n\n  \n")
    rejected(path, "empty file")


def test_header_only(tmp_path: Path) -> None:
    path = csv_file(tmp_path, HEADER)
    rejected(path, "row 1", "header only")


def test_latin1_bytes(tmp_path: Path) -> None:
    path = tmp_path / "latin1.csv"
    path.write_bytes(f"{HEADER}\n{ROW1}\npos\u00e9,0.93,1.01,-0.5,0.2,-0.1,1.2,1,0,0,0\n".encode("latin-1"))
    rejected(path, "row 3", "column 'pose'", "not UTF-8")
    path.write_bytes(f"{HEADER}\n{ROW1}\np2,0.93,1.01,-0.5,0.2\u00b5,-0.1,1.2,1,0,0,0\n".encode("cp1252"))
    rejected(path, "row 3", "column 'x'", "not UTF-8")


def test_utf16(tmp_path: Path) -> None:
    path = tmp_path / "utf16.csv"
    path.write_bytes(f"{HEADER}\n{ROW1}\n".encode("utf-16"))
    rejected(path, "row 1", "UTF-16", "not UTF-8")
    path.write_bytes(f"{HEADER}\n{ROW1}\n".encode("utf-16-le"))
    rejected(path, "row 1", "not UTF-8")


@pytest.mark.parametrize("column", ["x", "y", "z"])
def test_millimetres(tmp_path: Path, column: str) -> None:
    values = {"x": "0.1", "y": "0.2", "z": "1.3"}
    values[column] = "-1300.5"
    row = f"p2,0.93,1.01,-0.5,{values['x']},{values['y']},{values['z']},1,0,0,0"
    path = csv_file(tmp_path, HEADER, ROW1, row)
    rejected(path, "row 3", f"column '{column}'", "looks like millimetres, positions must be in metres")


@pytest.mark.parametrize(("column", "value"), [("sd_pos", "0"), ("sd_pos", "-1e-4"), ("sd_rot", "0.0")])
def test_non_positive_standard_deviation(tmp_path: Path, column: str, value: str) -> None:
    cells = {"sd_pos": "1e-4", "sd_rot": "1e-3"} | {column: value}
    path = csv_file(
        tmp_path, HEADER + ",sd_pos,sd_rot", ROW1 + ",1e-4,1e-3", ROW2 + f",{cells['sd_pos']},{cells['sd_rot']}"
    )
    rejected(path, "row 3", f"column '{column}'", "not positive")


def test_missing_file(tmp_path: Path) -> None:
    rejected(tmp_path / "nope.csv", "cannot read")


def test_joint_with_a_reserved_name(tmp_path: Path) -> None:
    path = csv_file(tmp_path, "pose,x,y,z", "a,0,0,1")
    rejected(path, "column 'x'", "reserved", actuated=["x"])


def test_errors_are_project_errors() -> None:
    assert issubclass(MeasurementError, McPinError)


# ----------------------------------------------------------------- check_enough


def test_check_enough(tmp_path: Path) -> None:
    full = read(csv_file(tmp_path, HEADER, ROW1, ROW2), ACTUATED)
    check_enough(full, 12)
    with pytest.raises(MeasurementError, match="fewer rows than the 13 identifiable parameters need"):
        check_enough(full, 13)
    position_only = full.subset([0, 1])
    position_only.quaternions = None
    check_enough(position_only, 6)
    with pytest.raises(MeasurementError) as caught:
        check_enough(position_only, 7)
    assert str(tmp_path / "data.csv") in str(caught.value)
    assert "2 rows x 3 = 6 equations" in str(caught.value)


# ------------------------------------------------------------------------ write


def test_write_refuses_what_read_would_refuse(tmp_path: Path) -> None:
    poses = random_poses(2)
    out = tmp_path / "w.csv"
    with pytest.raises(MeasurementError, match="row 3, column 'wrist'"):
        write(out, ["a", "b"], ACTUATED, [[1, 2, 3], [1, 2, np.nan]], poses, False)
    far = [poses[0], pin.SE3(np.eye(3), np.array([0.0, 1200.0, 0.0]))]
    with pytest.raises(MeasurementError, match="millimetres"):
        write(out, ["a", "b"], ACTUATED, np.zeros((2, 3)), far, True)
    with pytest.raises(MeasurementError, match="duplicate pose id"):
        write(out, ["a", "a"], ACTUATED, np.zeros((2, 3)), poses, True)
    with pytest.raises(MeasurementError, match="surrounding spaces"):
        write(out, ["a", " b"], ACTUATED, np.zeros((2, 3)), poses, True)
    with pytest.raises(MeasurementError, match="not positive"):
        write(out, ["a", "b"], ACTUATED, np.zeros((2, 3)), poses, True, sd_pos=[1.0, 0.0])
    with pytest.raises(MeasurementError, match="sd_rot"):
        write(out, ["a", "b"], ACTUATED, np.zeros((2, 3)), poses, True, sd_rot=[1.0, 1.0])
    with pytest.raises(MeasurementError, match="no poses"):
        write(out, [], ACTUATED, np.zeros((0, 3)), [], True)
    assert not out.exists()


def test_write_never_overwrites_an_input(tmp_path: Path) -> None:
    source = csv_file(tmp_path, HEADER, ROW1, ROW2)
    data = read(source, ACTUATED)
    before = source.read_bytes()
    with pytest.raises(OutputError):
        save(source, data, inputs=[source])
    assert source.read_bytes() == before
    assert isinstance(data, Measurements)
    assert measurements.MAX_POSITION == 50.0


@pytest.mark.parametrize("pose", ["a\x00b", "a\nb", "a\rb"])
def test_write_refuses_control_characters_in_a_pose_id(tmp_path: Path, pose: str) -> None:
    with pytest.raises(MeasurementError, match="line break or a NUL"):
        write(tmp_path / "nul.csv", [pose], ACTUATED, np.zeros((1, 3)), random_poses(1), True)


def test_multi_line_pose_id(tmp_path: Path) -> None:
    path = csv_file(tmp_path, HEADER, ROW1, '"p\n2"' + ROW2[2:])
    rejected(path, "row 3", "column 'pose'", "line break")
