"""Gepetto's robot.yaml read in full: rebuilt joints, closure type case, folder layouts, refusals.

The loop robots in tests/models are Gepetto's example-parallel-robots files,
unchanged (BSD-3, see their LICENSE).  Rebuilt joints are checked against an
independent construction: the same URDF with the joint written out (a
universal joint as two revolute joints), locked by hand (a fixed joint), or
the placement of a spherical joint composed with numpy.
"""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import mc_pin
from mc_pin.description import parse, read
from mc_pin.exceptions import MalformedXMLError, MissingFileError, OveractuatedError, RobotFileError, UnknownJointError
from mc_pin.export import to_urdf
from mc_pin.parameters import ParameterSet
from mc_pin.rebuild import universal_names

from conftest import FIVEBAR, REPO, load_script

MODELS = REPO / "tests" / "models"
#: scripts/closure_multistart.py: multi-start least squares on the closures, Pinocchio frames and SciPy only.
closure_check = load_script("closure_multistart")


def _copy(tmp_path: Path, name: str, yaml_text: str | None = None, urdf_name: str = "robot.urdf") -> Path:
    folder = tmp_path / name
    folder.mkdir()
    shutil.copy(MODELS / name / "robot.urdf", folder / urdf_name)
    if yaml_text is None:
        shutil.copy(MODELS / name / "robot.yaml", folder / "robot.yaml")
    else:
        (folder / "robot.yaml").write_text(yaml_text, encoding="utf-8")
    return folder


def _yaml_without(name: str, *keys: str) -> str:
    lines = (MODELS / name / "robot.yaml").read_text(encoding="utf-8").splitlines()
    return "\n".join(line for line in lines if line.split(":")[0] not in keys) + "\n"


# --- SPHERICAL -------------------------------------------------------------


def test_spherical_joints_let_the_loops_close() -> None:
    """disney_robot: the SPHERICAL entries are applied, and then its six loops close."""
    mech = mc_pin.load(MODELS / "disney_robot", tool="right_foot")
    listed = [n for n, k in mech.description.rebuilt.items() if k == "spherical"]
    assert len(listed) == 9  # the tenth entry names a joint the URDF does not have
    assert any("left_spherical_free_foot" in note for note in mech.description.notes)
    for name in listed:
        joint = mech.model.joints[mech.model.getJointId(name)]
        assert (joint.nq, joint.nv) == (4, 3)
    assert np.abs(mech.system.residual(mech.q_home)).max() < 1e-12


def test_without_the_spherical_joints_the_loops_stay_open(tmp_path) -> None:
    """The same files without joint_name / joint_type: the left leg's loops stay open, refused with the residual
    and the closure named; the right leg's, revolute where spherical joints belong, close only at isolated
    configurations (to 1e-7 m), so the loops let fewer actuators move than there are: refused, the closure named."""
    folder = _copy(tmp_path, "disney_robot", _yaml_without("disney_robot", "joint_name", "joint_type"))
    with pytest.raises(RobotFileError) as caught:
        mc_pin.load(folder, tool="left_foot")
    message = str(caught.value)
    assert "cannot assemble" in message and "residual" in message
    assert "closure 'loop" in message and "closedloop" in message
    assert closure_check.closest(folder, 5).best > 1e-3  # an independent solver cannot close them either
    with pytest.raises(OveractuatedError, match=r"only \d of these 6 actuators move independently.*opens closure 'loop"):
        mc_pin.load(folder, tool="right_foot")


def test_spherical_placement_is_the_joint_placement_times_the_rotation() -> None:
    mech = mc_pin.load(MODELS / "disney_robot", tool="right_foot")
    model, data = mech.model, mech.model.createData()
    q = pin.randomConfiguration(model, -np.ones(model.nq), np.ones(model.nq))
    pin.forwardKinematics(model, data, q)
    for name in mech.description.rebuilt:
        j = model.getJointId(name)
        x, y, z, w = q[model.joints[j].idx_q : model.joints[j].idx_q + 4]
        x, y, z, w = np.array([x, y, z, w]) / np.linalg.norm([x, y, z, w])
        rotation = np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
            ]
        )
        parent = data.oMi[model.parents[j]].homogeneous @ model.jointPlacements[j].homogeneous
        expected = parent.copy()
        expected[:3, :3] = parent[:3, :3] @ rotation
        assert np.abs(data.oMi[j].homogeneous - expected).max() < 1e-12


# --- FIXED -------------------------------------------------------------------


def test_fixed_joints_are_locked_at_zero() -> None:
    """digit_like_2legs_6D: every link sits where the unrebuilt URDF puts it with those joints at 0."""
    mech = mc_pin.load(MODELS / "digit_like_2legs_6D", tool="foot")
    fixed = [n for n, k in mech.description.rebuilt.items() if k == "fixed"]
    assert len(fixed) == 6
    full = pin.buildModelFromUrdf(str(MODELS / "digit_like_2legs_6D" / "robot.urdf"))
    assert mech.model.nq == full.nq - 6 and not any(mech.model.existJointName(n) for n in fixed)
    q = pin.randomConfiguration(mech.model, -np.ones(mech.model.nq), np.ones(mech.model.nq))
    q_full = np.zeros(full.nq)
    for j in range(1, mech.model.njoints):
        q_full[full.joints[full.getJointId(mech.model.names[j])].idx_q] = q[mech.model.joints[j].idx_q]
    data, data_full = mech.model.createData(), full.createData()
    pin.framesForwardKinematics(mech.model, data, q)
    pin.framesForwardKinematics(full, data_full, q_full)
    for frame_id, frame in enumerate(full.frames):
        if frame.type == pin.BODY:
            mine = data.oMf[mech.model.getFrameId(frame.name, pin.BODY)]
            assert np.abs(mine.homogeneous - data_full.oMf[frame_id].homogeneous).max() < 1e-12, frame.name
    assert np.abs(mech.system.residual(mech.q_home)).max() < 1e-12


# --- UJOINT ------------------------------------------------------------------

_CHAIN = """<robot name="chain">
  <link name="base"/><link name="l1"/>{middle}<link name="l2"/><link name="tool"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>
    <origin xyz="0 0 0.1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  {universal}
  <joint name="j3" type="fixed"><parent link="l2"/><child link="tool"/><origin xyz="0.05 0.02 0.3" rpy="0.1 0 0.2"/></joint>
  {extra}
</robot>"""
_ORIGIN = '<origin xyz="0.2 -0.1 0.05" rpy="0.3 -0.2 0.4"/>'
_LIMIT = '<limit lower="-1" upper="1" effort="1" velocity="1"/>'


def _chain_rebuilt(kind: str) -> str:
    joint = f'<joint name="u" type="revolute"><parent link="l1"/><child link="l2"/><axis xyz="0 0 1"/>{_ORIGIN}{_LIMIT}</joint>'
    return _CHAIN.format(middle="", universal=joint, extra=f'<joint_type joint="u" type="{kind}"/>')


def _chain_written_out(kind: str) -> str:
    a, b = kind[-2].lower(), kind[-1].lower()
    axis = {"x": "1 0 0", "y": "0 1 0", "z": "0 0 1"}
    joints = (
        f'<joint name="u_{a.upper()}" type="revolute"><parent link="l1"/><child link="mid"/><axis xyz="{axis[a]}"/>{_ORIGIN}{_LIMIT}</joint>'
        f'<joint name="u_{b.upper()}" type="revolute"><parent link="mid"/><child link="l2"/><axis xyz="{axis[b]}"/>{_LIMIT}</joint>'
    )
    return _CHAIN.format(middle='<link name="mid"/>', universal=joints, extra="")


@pytest.mark.parametrize("kind", ["UJOINT_XY", "UJOINT_YZ", "ujoint_zx", "UJOINT_ZY"])
def test_universal_joint_is_two_revolute_joints(kind) -> None:
    rebuilt = mc_pin.Mechanism(parse(_chain_rebuilt(kind), "rebuilt"), tool="tool")
    written = mc_pin.Mechanism(parse(_chain_written_out(kind), "written"), tool="tool")
    assert [j.name for j in rebuilt.arm] == [j.name for j in written.arm]
    for j_v in np.random.default_rng(3).uniform(-1, 1, (5, 3)):
        got, expected = rebuilt.tool_pose(j_v), written.tool_pose(j_v)
        assert np.abs(got.homogeneous - expected.homogeneous).max() < 1e-12


def test_universal_joint_from_a_yaml_beside_a_differently_named_urdf(tmp_path) -> None:
    """One URDF not named robot.urdf, a robot.yaml without loops: loads, the yaml's UJOINT applied."""
    folder = tmp_path / "chain"
    folder.mkdir()
    (folder / "chain.urdf").write_text(_chain_rebuilt("UJOINT_XY").replace('<joint_type joint="u" type="UJOINT_XY"/>', ""))
    (folder / "robot.yaml").write_text("name_mot: ['j1', 'u_X', 'u_Y']\njoint_name: ['u']\njoint_type: ['UJOINT_XY']\n")
    mech = mc_pin.load(folder, tool="tool")
    written = mc_pin.Mechanism(parse(_chain_written_out("UJOINT_XY"), "written"), tool="tool")
    assert not mech.closures and [j.name for j in mech.actuated] == ["j1", "u_X", "u_Y"]
    j_v = np.array([0.3, -0.4, 0.5])
    assert np.abs(mech.tool_pose(j_v).homogeneous - written.tool_pose(j_v).homogeneous).max() < 1e-12


def test_cardan_is_a_universal_joint_xy() -> None:
    """CARDAN, the name earlier releases of Gepetto's loader gave UJOINT_XY, builds the same two revolute joints."""
    rebuilt = mc_pin.Mechanism(parse(_chain_rebuilt("CARDAN"), "rebuilt"), tool="tool")
    written = mc_pin.Mechanism(parse(_chain_written_out("UJOINT_XY"), "written"), tool="tool")
    assert rebuilt.description.rebuilt == {"u": "ujoint_xy"}
    assert [j.name for j in rebuilt.arm] == [j.name for j in written.arm]
    j_v = np.array([0.3, -0.4, 0.5])
    assert np.abs(rebuilt.tool_pose(j_v).homogeneous - written.tool_pose(j_v).homogeneous).max() < 1e-12


_LOOP = "closed_loop: [['closedloop1_A', 'closedloop1_B']]\ntype: ['6D']\n"


def test_earlier_yaml_layout_reads_as_the_lists(tmp_path) -> None:
    """``name_mot: PATTERN`` / ``rotule_name: PATTERN`` (earlier releases' layout) = the joints listed by name."""
    earlier = read(_copy(tmp_path, "5bar_linkage", "name_mot: mot\nrotule_name: free\nLidmot: [0, 3]\n" + _LOOP))
    (tmp_path / "lists").mkdir()
    listed = read(
        _copy(tmp_path / "lists", "5bar_linkage", _LOOP + "name_mot: ['mot1', 'mot2']\n"
              "joint_name: ['free1', 'free2']\njoint_type: ['SPHERICAL', 'SPHERICAL']\n")
    )
    assert earlier.rebuilt == listed.rebuilt == {"free1": "spherical", "free2": "spherical"}
    assert sorted(earlier.actuated) == sorted(listed.actuated) == ["mot1", "mot2"]
    order = list(earlier.model.names)
    assert earlier.actuated == sorted(earlier.actuated, key=order.index)  # model order, as that loader took them
    assert earlier.model.nq == listed.model.nq


def test_earlier_layout_patterns(tmp_path) -> None:
    """A rotule_name no joint matches rebuilds nothing (that loader wrote it by default); a name_mot none matches is refused."""
    assert read(_copy(tmp_path, "5bar_linkage", "name_mot: mot\nrotule_name: to_rotule\n" + _LOOP)).rebuilt == {}
    (tmp_path / "none").mkdir()
    with pytest.raises(UnknownJointError) as caught:
        read(_copy(tmp_path / "none", "5bar_linkage", "name_mot: motor\n" + _LOOP))
    assert "name_mot" in str(caught.value) and "'motor'" in str(caught.value)


# --- closure types, folders, refusals -------------------------------------------


def test_closure_types_are_case_insensitive(tmp_path) -> None:
    folder = _copy(tmp_path, "5bar_linkage", (FIVEBAR / "robot.yaml").read_text().replace("'6d'", "'6D'"))
    upper, lower = read(folder), read(FIVEBAR)
    assert [c.kind for c in upper.closures] == [c.kind for c in lower.closures] == ["6d"]
    assert upper.closures[0].frame2_to_joint2 == lower.closures[0].frame2_to_joint2


def test_folder_with_two_urdfs_and_no_robot_urdf(tmp_path) -> None:
    folder = _copy(tmp_path, "5bar_linkage", urdf_name="a.urdf")
    shutil.copy(folder / "a.urdf", folder / "b.urdf")
    with pytest.raises(MissingFileError) as caught:
        read(folder)
    assert "a.urdf" in str(caught.value) and "b.urdf" in str(caught.value)


@pytest.mark.parametrize(
    ("extra", "error", "named"),
    [
        ("joint_name: ['free1']\njoint_type: ['BALL']\n", MalformedXMLError, "BALL"),
        ("joint_name: ['free1']\njoint_type: ['BALL']\n", MalformedXMLError, "CARDAN"),  # the accepted names listed
        ("joint_name: ['free1', 'free2']\njoint_type: ['SPHERICAL']\n", MalformedXMLError, "joint_type"),
        ("joint_name: ['mot1']\njoint_type: ['FIXED']\n", UnknownJointError, "mot1"),
        ("joint_name: ['free1', 'free1']\njoint_type: ['SPHERICAL', 'FIXED']\n", MalformedXMLError, "twice"),
    ],
)
def test_rebuild_entries_refused(tmp_path, extra, error, named) -> None:
    folder = _copy(tmp_path, "5bar_linkage", (FIVEBAR / "robot.yaml").read_text() + extra)
    with pytest.raises(error) as caught:
        read(folder)
    assert named in str(caught.value) and "robot.yaml" in str(caught.value)


def test_joint_type_element_naming_no_joint_is_refused() -> None:
    text = _chain_rebuilt("SPHERICAL").replace('joint="u"', 'joint="nowhere"')
    with pytest.raises(UnknownJointError, match="nowhere"):
        parse(text, "chain")


def test_loops_that_cannot_close_as_written_are_refused() -> None:
    """kangaroo_like_2legs (its 3D/6D types read): no start closes its 24 loops; the error says by how much and where."""
    with pytest.raises(RobotFileError) as caught:
        mc_pin.load(MODELS / "kangaroo_like_2legs", tool="foot_right")
    message = str(caught.value)
    assert "cannot assemble" in message and "closure 'loop" in message and ("_3D" in message or "_6D" in message)
    # Independently (Pinocchio's frames, SciPy's least squares, none of mc-pin): the loop named cannot close even alone.
    frame_a = re.search(r"closure '[^']+' \([36]d, (\S+) to ", message).group(1)
    alone = closure_check.closest(MODELS / "kangaroo_like_2legs", 5, only=frame_a)
    assert alone.best > 1e-2


@pytest.mark.loop_robots
def test_no_configuration_closes_the_kangaroo_like_loops() -> None:
    """Multi-start least squares over the whole configuration, 100 starts: every start leaves the 24 loops open by > 1 cm."""
    check = closure_check.closest(MODELS / "kangaroo_like_2legs", 100)
    assert check.best > 1e-2
    # The same search closes loops that can close: Gepetto's planar delta, to round-off.
    assert closure_check.closest(MODELS / "robot_delta", 3).best < 1e-12


# --- export -------------------------------------------------------------------


def test_export_keeps_the_rebuilt_joints() -> None:
    """A calibrated disney_robot written as URDF loads on its own, spherical joints included."""
    nominal = mc_pin.load(MODELS / "disney_robot", tool="right_foot")
    params = ParameterSet(nominal).select("base.*", "spherical_free_foot.*", "*.offset")
    calibrated = params.apply(np.random.default_rng(2).normal(0.0, 1e-4, len(params)))
    back = mc_pin.Mechanism(parse(to_urdf(calibrated), "exported"), tool="right_foot", q_guess=calibrated.q_home)
    assert back.description.rebuilt == nominal.description.rebuilt
    assert np.abs(back.tool_pose_at(calibrated.q_home).homogeneous - calibrated.tool_pose_at(calibrated.q_home).homogeneous).max() < 1e-12


@pytest.mark.parametrize("kind", ["UJOINT_XY", "UJOINT_ZY"])
def test_export_writes_out_a_universal_joint_whose_second_axis_moved(kind) -> None:
    """A calibration that moves a universal joint's second revolute joint (identity on the first in the file)
    is written as the two revolute joints and a link between them: the file reloads with the same tool poses.
    (Its halves are actuated here, a serial chain: their encoder offsets need elements of their own too.)"""
    nominal = mc_pin.Mechanism(parse(_chain_rebuilt(kind), "rebuilt"), tool="tool")
    second = universal_names("u", kind.lower())[1]
    params = ParameterSet(nominal).select(f"{second}.*", "j1.*")
    calibrated = params.apply(np.random.default_rng(4).normal(0.0, 1e-3, len(params)))
    text = to_urdf(calibrated)
    back = mc_pin.Mechanism(parse(text, "exported"), tool="tool")
    assert back.description.rebuilt == {} and "<joint_type" not in text
    assert [j.name for j in back.arm] == [j.name for j in nominal.arm]
    for j_v in np.random.default_rng(5).uniform(-1, 1, (4, 3)):
        assert np.abs(back.tool_pose(j_v).homogeneous - calibrated.tool_pose(j_v).homogeneous).max() < 1e-12


# --- determinacy on the tool ------------------------------------------------------


def test_a_leg_spinning_about_its_own_axis_is_internal() -> None:
    """wl16_like: each sphere-prism-sphere leg spins freely; the foot pose is determined, so it loads."""
    mech = mc_pin.load(MODELS / "wl16_like", tool="foot")
    assert mech.internal_arm_joints and not mech.independent
    # The free motion moves no actuator and not the tool: the tool Jacobian along the
    # closure Jacobian's null space (actuators held) vanishes, by an SVD of its own.
    _, closure = mech.system.residual_and_jacobian(mech.q_home)
    free = closure[:, mech._nonact_v]
    _, s, vt = np.linalg.svd(free)
    null = vt[int(np.sum(s > 1e-9 * s[0])) :]
    assert null.shape[0] >= 1
    tool = mech.tool_jacobian_at(mech.q_home)[:, mech._nonact_v]
    assert np.abs(tool @ null.T).max() < 1e-9
    assert mech.describe()["internal_arm_joints"] == mech.internal_arm_joints


# --- every folder: Jacobians two ways ------------------------------------------------

LOOP_ROBOTS = [
    ("5bar_linkage", "effector"),
    ("robot_delta", "eff"),
    ("cassie_like", "foot"),
    ("digit_like_2legs_6D", "foot"),
    ("disney_robot", "right_foot"),
    ("wl16_like", "foot"),
]


@pytest.mark.parametrize(("folder", "tool"), LOOP_ROBOTS)
def test_observation_jacobians_agree_on_every_loop_robot(folder, tool) -> None:
    """Implicit function theorem on Pinocchio's Jacobians against CasADi's derivative of its own kinematics."""
    from mc_pin.derivatives import closable, observation_jacobian
    from mc_pin.simulation import reachable_poses, workspace

    mech = mc_pin.load(MODELS / folder, tool=tool)
    params, _ = closable(ParameterSet(mech))
    _, readings = reachable_poses(mech, workspace(mech), np.random.default_rng(0), 1)
    reference = observation_jacobian(mech, params, readings[0], "pinocchio")
    other = observation_jacobian(mech, params, readings[0], "autodiff")
    assert np.abs(other - reference).max() < 1e-9 * np.abs(reference).max()


# --- actuators the loops constrain -------------------------------------------------

FOURBAR = MODELS / "fourbar_two_motors"


def _fourbar_closure_residual(fixed: dict[str, float]) -> float:
    """Smallest 6d closure residual of the four-bar with the joints ``fixed`` held (Pinocchio and SciPy only)."""
    from scipy.optimize import least_squares

    model = pin.buildModelFromUrdf(str(FOURBAR / "robot.urdf"))
    data = model.createData()
    a, b = model.getFrameId("coupler_end"), model.getFrameId("pin_end")
    held = {model.joints[model.getJointId(n)].idx_q: v for n, v in fixed.items()}
    free = [i for i in range(model.nq) if i not in held]

    def residual(x: np.ndarray) -> np.ndarray:
        q = np.zeros(model.nq)
        q[free] = x
        for i, v in held.items():
            q[i] = v
        pin.framesForwardKinematics(model, data, q)
        return pin.log6(data.oMf[a].inverse() * data.oMf[b]).vector

    return float(np.abs(least_squares(residual, np.zeros(len(free)), xtol=1e-15, ftol=1e-15).fun).max())


def test_actuators_the_loops_constrain_are_refused(tmp_path) -> None:
    """A four-bar (one degree of freedom) with two motors: refused naming them; one motor loads with mobility 1.

    Independently (SciPy on Pinocchio frames): the crank alone moved leaves the
    loop closable, crank and rocker moved independently do not.
    """
    with pytest.raises(OveractuatedError) as caught:
        mc_pin.load(FOURBAR, tool="tool")
    message = str(caught.value)
    assert "robot.urdf" in message and "j1, j3" in message and "only 1 of these 2" in message and "opens closure 'loop1'" in message
    folder = _copy(tmp_path, "fourbar_two_motors", (FOURBAR / "robot.yaml").read_text().replace("['j1', 'j3']", "['j1']"))
    mech = mc_pin.load(folder, tool="tool")
    assert mech.mobility == 1 and [j.name for j in mech.actuated] == ["j1"]
    assert _fourbar_closure_residual({"j1": 0.2}) < 1e-8
    assert _fourbar_closure_residual({"j1": 0.2, "j3": -0.2}) > 1e-3


# --- name_mot --------------------------------------------------------------


def test_loops_without_name_mot_blame_the_yaml_key(tmp_path) -> None:
    folder = _copy(tmp_path, "5bar_linkage", _yaml_without("5bar_linkage", "name_mot"))
    with pytest.raises(MalformedXMLError, match=r"robot\.yaml: name_mot: no actuated joints"):
        read(folder)


def test_a_motor_listed_twice_in_name_mot_is_named(tmp_path) -> None:
    motors = re.search(r"name_mot:\s*\[([^\]]*)\]", (MODELS / "5bar_linkage" / "robot.yaml").read_text()).group(1)
    first = motors.split(",")[0].strip()
    yaml_text = _yaml_without("5bar_linkage", "name_mot") + f"name_mot: [{first}, {first}]\n"
    with pytest.raises(MalformedXMLError, match=r"robot\.yaml: name_mot\[1\]: joint '.*' is listed twice"):
        read(_copy(tmp_path, "5bar_linkage", yaml_text))


# --- a spherical joint on the tool's path ---------------------------------------


def _ball_free_pose(mech: mc_pin.Mechanism, q: np.ndarray) -> pin.SE3:
    """The tool pose at ``q`` computed on the file's model with the ball a Pinocchio spherical joint: the
    three revolute angles (XYZ) turned into the ball's quaternion, every other joint copied by name."""
    original = read(MODELS / "custom_1").model
    q0, data = pin.neutral(original), original.createData()
    for j in range(1, original.njoints):
        name, joint = original.names[j], original.joints[j]
        if name in mech.description.rebuilt and mech.description.rebuilt[name] == "spherical_xyz":
            x, y, z = (q[mech.model.joints[mech.model.getJointId(n)].idx_q] for n in universal_names(name, "spherical_xyz"))
            rotation = pin.utils.rotate("x", x) @ pin.utils.rotate("y", y) @ pin.utils.rotate("z", z)
            q0[joint.idx_q : joint.idx_q + 4] = pin.Quaternion(rotation).coeffs()
        elif joint.nq == 1:
            q0[joint.idx_q] = q[mech.model.joints[mech.model.getJointId(name)].idx_q]
        else:
            source = mech.model.joints[mech.model.getJointId(name)]
            q0[joint.idx_q : joint.idx_q + joint.nq] = q[source.idx_q : source.idx_q + source.nq]
    pin.framesForwardKinematics(original, data, q0)
    return data.oMf[original.getFrameId("bout_pied")]


def test_a_spherical_joint_on_the_tool_path_is_three_revolute_joints() -> None:
    """Gepetto's custom_1: its platform hangs on leg 1 by a ball (to_rotule_1), the other legs close on it.  On
    the tool's path every joint is a 1-DoF coordinate: the ball is three revolute joints about its frame's axes,
    and the tool pose at g(a) equals the one computed with Pinocchio's spherical joint at the same rotation."""
    mech = mc_pin.load(MODELS / "custom_1", tool="bout_pied")
    assert [j.name for j in mech.arm][-3:] == ["to_rotule_1_X", "to_rotule_1_Y", "to_rotule_1_Z"]
    assert mech.mobility == 6 and mech.description.rebuilt["to_rotule_1"] == "spherical_xyz"
    assert mech.description.rebuilt["to_rotule_2"] == "spherical"  # off the path: still Pinocchio's ball
    for j_v in mech.arm_values(mech.q_home) + np.random.default_rng(4).uniform(-0.1, 0.1, (4, 6)):
        q = mech.configuration_from_joints(j_v)
        np.testing.assert_allclose(mech.tool_pose_at(q).homogeneous, _ball_free_pose(mech, q).homogeneous, atol=1e-12)
    names = ParameterSet(mech).names
    assert "to_rotule_1_X.x" in names and not any(n.startswith(("to_rotule_1_Y.", "to_rotule_1_Z.")) for n in names)


def test_a_spherical_joint_on_the_tool_path_exports() -> None:
    """custom_1 with errors on its parameters (the ball's placement among them), written as URDF: the ball is
    declared SPHERICAL_XYZ and the file reloads to the same tool poses."""
    nominal = mc_pin.load(MODELS / "custom_1", tool="bout_pied")
    params = ParameterSet(nominal)
    calibrated = params.apply(np.random.default_rng(2).normal(0.0, 1e-4, len(params)))
    text = to_urdf(calibrated)
    assert re.search(r'<joint_type joint="to_rotule_1" type="SPHERICAL_XYZ"\s*/>', text)
    back = mc_pin.Mechanism(parse(text, "exported"), tool="bout_pied", q_guess=calibrated.q_home)
    for j_v in calibrated.arm_values(calibrated.q_home) + np.random.default_rng(5).uniform(-0.1, 0.1, (3, 6)):
        np.testing.assert_allclose(back.tool_pose(j_v).homogeneous, calibrated.tool_pose(j_v).homogeneous, atol=1e-12)
