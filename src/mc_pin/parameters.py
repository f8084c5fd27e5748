"""Named geometric parameters of a mechanism, and applying their errors.

Kinds and names:

- ``<joint>.x .y .z .rx .ry .rz`` (kind ``joint``): 6D error of a joint
  placement, right-multiplied: P <- P exp6([x y z; rx ry rz]) (m, rad).
- ``<joint>.alpha .a .theta .d`` (kind ``dh``): Craig modified-DH values of an
  arm joint whose URDF origin is exactly Rx(alpha) Tx(a) Rz(theta) Tz(d) with
  its axis along +z (paper eqs. 15-20).  P = F Rx(alpha) Tx(a) Ry(beta)
  Rz(theta) Tz(d), F the fixed joints before it.  Nominal values are the DH
  values.  Where the joint's axis is parallel to the previous arm joint's, or
  nearly (angle below :data:`PARALLEL_BOUND`), the set also has Hayati's
  ``<joint>.beta`` (rotation about the y axis after Rx(alpha) Tx(a), nominal
  0): without it a tilt of the axis about that y axis has no parameter.
  ``--params`` may ask for the 6D kinds of such a joint too
  (``elbow_joint.rx``, ``elbow_joint.r*``): they are not in the default set.
- ``<joint>.offset`` (kind ``offset``): encoder offset of an actuated joint,
  true value = reading + offset.  Nominal value: the file's
  ``<calibration rising>`` (0 when absent).
- ``<closure>.frame2.x .y .z`` (and ``.rx .ry .rz`` for 6d closures, kind
  ``frame2``): the distal attachment, right-multiplied on frame 2.
- ``base.*`` (world to root) and ``tool.*`` (tool frame on its link), 6D,
  right-multiplied; ``base`` moves every joint attached to the root and every
  closure frame on the root.

The paper's groups (eq. 34): ``a_v`` (offsets), ``a_f`` (leg parameters: every
non-arm joint and every closure frame), ``j_f`` (arm joint parameters),
``base``, ``tool``.  Values of 6D kinds are error coordinates, nominal 0.
"""

from __future__ import annotations

import fnmatch
from dataclasses import dataclass
from functools import cached_property
from typing import Literal

import numpy as np
import pinocchio as pin
from lxml import etree

from .description import origin_placement
from .exceptions import ParameterError
from .mechanism import Joint, Mechanism
from .mimic import MimicJoint, is_mimic, mimic_motion
from .rebuild import inner_joints

Kind = Literal["joint", "dh", "offset", "frame2", "base", "tool"]
AXES_6D = ("x", "y", "z", "rx", "ry", "rz")
AXES_DH = ("alpha", "a", "theta", "d", "beta")

#: Consecutive arm joint axes closer to parallel than this angle (rad) give the
#: later joint Hayati's beta (5 deg: modified DH's d and a are already
#: ill-conditioned there).
PARALLEL_BOUND = np.deg2rad(5.0)

#: Manufacturing tolerance of a parameter: the standard deviation of its error, by
#: unit (m, rad; the paper's section 5): lengths 0.1 mm, angles 0.1 deg (encoder offsets: 0.1 mm or 0.1 deg).
MANUFACTURING_SD = {"m": 1e-4, "rad": np.deg2rad(0.1)}


@dataclass(frozen=True)
class Parameter:
    """One named geometric parameter.

    Attributes:
        name: ``<owner>.<axis>``.
        kind: See the module docstring.
        index: Joint id (joint, dh), actuator index (offset), closure index
            (frame2), 0 (base, tool).
        axis: 0-5 for 6D kinds (x y z rx ry rz), 0-3 for dh (alpha a theta d).
        unit: ``"m"`` or ``"rad"``.
        group: The paper's group: ``a_v``, ``a_f``, ``j_f``, ``base``, ``tool``.
    """

    name: str
    kind: Kind
    index: int
    axis: int
    unit: str
    group: str


@dataclass(frozen=True)
class DHFrame:
    """A joint placement written as F Rx(alpha) Tx(a) Rz(theta) Tz(d)."""

    prefix: pin.SE3
    values: np.ndarray  # alpha, a, theta, d, beta (rad, m, rad, m, rad); beta nominal 0
    parallel: bool = False  # axis (nearly) parallel to the previous arm joint's: beta is a parameter


def mdh_placement(alpha: float, a: float, theta: float, d: float, beta: float = 0.0) -> pin.SE3:
    """Craig's modified-DH link transform with Hayati's beta: Rx(alpha) Tx(a) Ry(beta) Rz(theta) Tz(d)."""
    ca, sa, ct, st = np.cos(alpha), np.sin(alpha), np.cos(theta), np.sin(theta)
    cb, sb = np.cos(beta), np.sin(beta)
    rx = np.array([[1.0, 0.0, 0.0], [0.0, ca, -sa], [0.0, sa, ca]])
    ry = np.array([[cb, 0.0, sb], [0.0, 1.0, 0.0], [-sb, 0.0, cb]])
    rz = np.array([[ct, -st, 0.0], [st, ct, 0.0], [0.0, 0.0, 1.0]])
    rotation = rx @ ry @ rz
    return pin.SE3(rotation, np.array([a, 0.0, 0.0]) + rotation[:, 2] * d)


def decompose_mdh(origin: pin.SE3, tol: float = 1e-9) -> np.ndarray | None:
    """(alpha, a, theta, d) when ``origin`` is exactly Rx(alpha) Tx(a) Rz(theta) Tz(d), else None."""
    rotation, p = origin.rotation, origin.translation
    if abs(rotation[0, 2]) > tol:
        return None
    alpha = np.arctan2(-rotation[1, 2], rotation[2, 2])
    theta = np.arctan2(-rotation[0, 1], rotation[0, 0])
    d = -p[1] * np.sin(alpha) + p[2] * np.cos(alpha)
    values = np.array([alpha, p[0], theta, d, 0.0])
    if not (mdh_placement(*values).homogeneous - origin.homogeneous).__abs__().max() < tol:
        return None
    return values


def all_parameters(mech: Mechanism, dh: bool = True) -> list[Parameter]:
    """Every parameter of a mechanism, in the paper's order (eq. 34).

    base, a_v (offsets), a_f (leg joints, closure frames), j_f (arm joints
    and mimic joints on the path: modified DH where the URDF origin decomposes
    and ``dh``, else 6D), tool.  A mimic joint has no offset parameter: its
    value is its leader's (:mod:`mc_pin.mimic`).  A spherical joint on the
    path, three revolute joints (:func:`mc_pin.rebuild.inner_joints`), has
    the first one's placement only: its axes meet at its centre.
    """
    chain_ids = {j.id for j in mech.chain}
    params = [Parameter(f"base.{a}", "base", 0, k, _unit6(k), "base") for k, a in enumerate(AXES_6D)]
    params += [Parameter(f"{j.name}.offset", "offset", k, 0, _joint_unit(mech, j.id), "a_v") for k, j in enumerate(mech.actuated)]
    dh_frames = _dh_frames(mech) if dh else {}
    legs: list[Joint | MimicJoint] = [*mech.joints.values(), *mech.mimics]  # mimic joints in the loops too
    for joint in legs:
        if joint.id in chain_ids:
            continue
        params += [Parameter(f"{joint.name}.{a}", "joint", joint.id, k, _unit6(k), "a_f") for k, a in enumerate(AXES_6D)]
    # Closures of a Gepetto sidecar name existing frames (joint frames): their
    # errors are those joints' placement errors, already listed.
    for index, closure in enumerate([] if mech.description.named_closures else mech.closures):
        axes = AXES_6D if closure.kind == "6d" else AXES_6D[:3]
        params += [Parameter(f"{closure.name}.frame2.{a}", "frame2", index, k, _unit6(k), "a_f") for k, a in enumerate(axes)]
    inner = inner_joints(mech.description.rebuilt)  # a ball's second and third axes: on its centre by construction
    for joint in mech.chain:  # arm joints and the mimic joints on the path
        if joint.name in inner:
            continue
        if joint.id in dh_frames:
            params += [
                Parameter(f"{joint.name}.{a}", "dh", joint.id, k, "m" if a in ("a", "d") else "rad", "j_f")
                for k, a in enumerate(AXES_DH)
                if a != "beta" or dh_frames[joint.id].parallel
            ]
        else:
            params += [Parameter(f"{joint.name}.{a}", "joint", joint.id, k, _unit6(k), "j_f") for k, a in enumerate(AXES_6D)]
    params += [Parameter(f"tool.{a}", "tool", 0, k, _unit6(k), "tool") for k, a in enumerate(AXES_6D)]
    return params


def on_request(mech: Mechanism) -> list[Parameter]:
    """Parameters only an explicit name or glob selects: the 6D kinds of the modified-DH arm and mimic joints."""
    return [
        Parameter(f"{joint.name}.{a}", "joint", joint.id, k, _unit6(k), "j_f")
        for joint in mech.chain
        if joint.id in _dh_frames(mech)
        for k, a in enumerate(AXES_6D)
    ]


class ParameterSet:
    """An ordered set of parameters over a nominal mechanism.

    The nominal mechanism is never mutated: :meth:`apply` builds a new one.
    """

    def __init__(self, mech: Mechanism, parameters: list[Parameter] | None = None) -> None:
        self.mech = mech
        self._all = all_parameters(mech)
        self.parameters = list(self._all if parameters is None else parameters)
        names = self.names
        if len(set(names)) != len(names):
            raise ParameterError("parameters", "duplicate parameter names")

    # -------------------------------------------------------------- selection

    @classmethod
    def from_names(cls, mech: Mechanism, names: list[str]) -> ParameterSet:
        """Parameters by exact name, in the given order."""
        full = {p.name: p for p in all_parameters(mech) + on_request(mech)}
        for name in names:
            if name not in full:
                if name.endswith((".alpha", ".a", ".theta", ".d", ".beta")) and name.rsplit(".", 1)[0] in mech.joints:
                    raise ParameterError(
                        name, "joint has no modified-DH form", "its URDF origin is not Rx(alpha) Tx(a) Rz(theta) Tz(d) with a +z axis"
                    )
                raise ParameterError(name, "unknown parameter", "see mc-pin jacobians or ParameterSet(mech).names")
        return cls(mech, [full[n] for n in names])

    def select(self, *patterns: str) -> ParameterSet:
        """The parameters whose names match any glob (``"leg*.offset"``, ``"arm*"``), in set order.

        A pattern without a dot also matches every parameter of that owner
        (``"arm*"`` selects ``arm_theta1.alpha``...).
        """
        chosen = []
        names = set(self.names)
        # 6D kinds of modified-DH joints: by their own name or glob only, when
        # it matches none of that joint's default kinds ("elbow.r*", not "elbow.*").
        extra = [p for p in on_request(self.mech) if p.name not in names]
        for pattern in patterns:
            matched = [p for p in self.parameters if fnmatch.fnmatchcase(p.name, pattern) or fnmatch.fnmatchcase(p.name, pattern + ".*")]
            defaults = {p.index for p in matched if p.kind == "dh"}
            matched += [p for p in extra if fnmatch.fnmatchcase(p.name, pattern) and p.index not in defaults]
            if not matched:
                raise ParameterError(pattern, "matches no parameter", "names look like leg1_u1.x, arm_l.alpha, leg1.frame2.z, base.x")
            chosen += [p for p in matched if p not in chosen]
        order = {p.name: k for k, p in enumerate(_ordered(self.parameters, extra))}
        return ParameterSet(self.mech, sorted(chosen, key=lambda p: order[p.name]))

    def subset(self, indices) -> ParameterSet:
        """The parameters at the given positions."""
        return ParameterSet(self.mech, [self.parameters[int(k)] for k in indices])

    # ------------------------------------------------------------- accessors

    def __len__(self) -> int:
        return len(self.parameters)

    @property
    def names(self) -> list[str]:
        return [p.name for p in self.parameters]

    @property
    def units(self) -> list[str]:
        return [p.unit for p in self.parameters]

    @property
    def groups(self) -> list[str]:
        return [p.group for p in self.parameters]

    @property
    def tolerances(self) -> np.ndarray:
        """Manufacturing standard deviations (MANUFACTURING_SD): 0.1 mm, 0.1 deg."""
        return np.array([MANUFACTURING_SD[p.unit] for p in self.parameters])

    def moves_body(self, joint: int) -> np.ndarray:
        """Mask of the parameters whose error moves the bodies carried by ``joint``.

        Joint and DH errors of the joints supporting it, and the base errors.
        (Closure-frame, tool and offset errors move no body.)
        """
        cache = self.__dict__.setdefault("_moves_body", {})
        if joint not in cache:
            support = set(self.mech.model.supports[joint])
            cache[joint] = np.array(
                [(p.kind in ("joint", "dh") and p.index in support) or p.kind == "base" for p in self.parameters]
            )
        return cache[joint]

    def owner_columns(self) -> dict[tuple[str, int], list[int]]:
        """Positions of the parameters of each owner: (kind, index) -> columns."""
        cache = self.__dict__.get("_owner_columns")
        if cache is None:
            cache = {}
            for k, p in enumerate(self.parameters):
                cache.setdefault((p.kind, p.index if p.kind not in ("base", "tool") else 0), []).append(k)
            self.__dict__["_owner_columns"] = cache
        return cache

    def kind_mask(self, kind: str, index: int | None = None) -> np.ndarray:
        """Mask of the parameters of a kind (and owner index)."""
        cache = self.__dict__.setdefault("_kind_mask", {})
        if (kind, index) not in cache:
            cache[(kind, index)] = np.array([p.kind == kind and (index is None or p.index == index) for p in self.parameters])
        return cache[(kind, index)]

    def offset_columns(self) -> list[tuple[int, int]]:
        """(column, actuator index) of the encoder-offset parameters."""
        cache = self.__dict__.get("_offset_columns")
        if cache is None:
            cache = [(k, p.index) for k, p in enumerate(self.parameters) if p.kind == "offset"]
            self.__dict__["_offset_columns"] = cache
        return cache

    @cached_property
    def dh_frames(self) -> dict[int, DHFrame]:
        return _dh_frames(self.mech)

    @property
    def nominal(self) -> np.ndarray:
        """Nominal values: DH values, file offsets, 0 for 6D error coordinates."""
        values = np.zeros(len(self))
        for k, p in enumerate(self.parameters):
            if p.kind == "dh":
                values[k] = self.dh_frames[p.index].values[p.axis]
            elif p.kind == "offset":
                values[k] = self.mech.offsets[p.index]
        return values

    # ---------------------------------------------------------------- apply

    def errors_by_owner(self, delta: np.ndarray) -> dict[tuple[str, int], np.ndarray]:
        """Group the errors by what they perturb: (kind, index) -> 6 or 4 values."""
        delta = self._check(delta)
        owners: dict[tuple[str, int], np.ndarray] = {}
        for key, columns in self.owner_columns().items():
            values = np.zeros(1 if key[0] == "offset" else len(AXES_DH) if key[0] == "dh" else 6)
            for k in columns:
                values[self.parameters[k].axis] += delta[k]
            owners[key] = values
        return owners

    def apply(self, delta: np.ndarray) -> Mechanism:
        """A new mechanism with the parameter errors ``delta`` (m, rad) applied.

        DH errors add to the DH values; 6D errors right-multiply exp6(delta);
        offsets add.  The nominal mechanism is not modified.
        """
        nominal = self.mech
        model = pin.Model(nominal.model)
        closures = list(nominal.closures)
        offsets = nominal.offsets.copy()
        owners = self.errors_by_owner(delta)
        world_to_root = pin.SE3.Identity()
        for (kind, index), values in owners.items():
            if kind == "dh":
                frame = self.dh_frames[index]
                model.jointPlacements[index] = frame.prefix * mdh_placement(*(frame.values + values))
        for (kind, index), values in owners.items():
            if kind == "joint":
                model.jointPlacements[index] = model.jointPlacements[index] * pin.exp6(values)
            elif kind == "offset":
                offsets[index] += values[0]
            elif kind == "frame2":
                closures[index] = closures[index].with_frame2(closures[index].frame2_to_joint2 * pin.exp6(values))
            elif kind == "tool":
                frame = model.frames[nominal.tool_frame]
                frame.placement = frame.placement * pin.exp6(values)
                model.frames[nominal.tool_frame] = frame
            elif kind == "base":
                world_to_root = pin.exp6(values)
                _move_base(model, closures, world_to_root)
        mech = nominal.derived(model, closures, offsets)
        mech.world_to_root = world_to_root * nominal.world_to_root
        return mech

    def _check(self, delta: np.ndarray) -> np.ndarray:
        delta = np.asarray(delta, dtype=float).reshape(-1)
        if delta.size != len(self):
            raise ParameterError("delta", f"expected {len(self)} values, got {delta.size}")
        if not np.all(np.isfinite(delta)):
            raise ParameterError("delta", "parameter errors must be finite")
        return delta


def _ordered(parameters: list[Parameter], extra: list[Parameter]) -> list[Parameter]:
    """``parameters`` with each joint's ``extra`` ones right after that joint's last one."""
    result = list(parameters)
    for p in extra:
        owners = [k for k, q in enumerate(result) if q.index == p.index and q.kind in ("dh", "joint")]
        result.insert(owners[-1] + 1 if owners else len(result), p)
    return result


def _move_base(model: pin.Model, closures: list, world_to_root: pin.SE3) -> None:
    """Left-multiply what hangs on the world by ``world_to_root`` (in place): the root joints'
    placements, the frames of links fixed to the root (the root link itself is the world),
    and the closure frames on the world."""
    for j in range(1, model.njoints):
        if model.parents[j] == 0:
            model.jointPlacements[j] = world_to_root * model.jointPlacements[j]
    root_link = _root_link(model)
    for frame_id, frame in enumerate(model.frames):
        if frame_id > 0 and frame.parentJoint == 0 and frame_id != root_link:
            frame.placement = world_to_root * frame.placement
            model.frames[frame_id] = frame
    for k, closure in enumerate(closures):
        if closure.joint1 == 0:
            closure = _replace_frame1(closure, world_to_root * closure.frame1_to_joint1)
        if closure.joint2 == 0:
            closure = closure.with_frame2(world_to_root * closure.frame2_to_joint2)
        closures[k] = closure


def _root_link(model: pin.Model) -> int:
    """Frame id of the root link (the first body frame on the universe), or -1."""
    return next((k for k, f in enumerate(model.frames) if f.type == pin.BODY and f.parentJoint == 0), -1)


def _replace_frame1(closure, frame1_to_joint1: pin.SE3):
    from dataclasses import replace

    return replace(closure, frame1_to_joint1=frame1_to_joint1.copy())


def _unit6(axis: int) -> str:
    return "m" if axis < 3 else "rad"


def _joint_unit(mech: Mechanism, joint_id: int) -> str:
    return "m" if mech.model.joints[joint_id].shortname().startswith("JointModelP") else "rad"


def _dh_frames(mech: Mechanism) -> dict[int, DHFrame]:
    """Modified-DH form of every arm or mimic joint on the path whose URDF origin decomposes, with a +z axis.

    Cached on the mechanism (it never changes).  ``parallel`` marks the joints
    whose axis is within PARALLEL_BOUND of the previous joint's on the path at home.
    """
    cached = mech.__dict__.get("_dh_frames")
    if cached is not None:
        return cached
    root = etree.fromstring(mech.description.urdf.encode("utf-8"))
    elements = {e.get("name"): e for e in root.findall("joint")}
    axes = arm_axes(mech)
    frames = {}
    for k, joint in enumerate(mech.chain):
        element = elements.get(joint.name)
        if element is None:
            continue
        axis = element.find("axis")
        direction = np.array([float(v) for v in axis.get("xyz").split()]) if axis is not None and axis.get("xyz") else np.array([1.0, 0, 0])
        if not np.allclose(direction / np.linalg.norm(direction), [0, 0, 1], atol=1e-12):
            continue
        origin = origin_placement(element.find("origin"), joint.name)
        values = decompose_mdh(origin)
        if values is None:
            continue
        prefix = mech.model.jointPlacements[joint.id] * origin.inverse()
        parallel = k > 0 and abs(float(np.linalg.norm(np.cross(axes[k - 1], axes[k])))) < np.sin(PARALLEL_BOUND)
        frames[joint.id] = DHFrame(prefix, values, parallel)
    mech.__dict__["_dh_frames"] = frames
    return frames


def arm_axes(mech: Mechanism) -> np.ndarray:
    """Unit direction in the world at home of each joint axis on the path, :attr:`Mechanism.chain` (arm
    and mimic joints, n x 3): angular for revolute, linear for prismatic."""
    model, data = mech.model, mech.model.createData()
    pin.forwardKinematics(model, data, mech.q_home)
    axes = []
    for joint in mech.chain:
        if is_mimic(model, joint.id):
            local = mimic_motion(model, joint.id).axis
        else:
            jdata = model.joints[joint.id].createData()
            model.joints[joint.id].calc(jdata, mech.q_home)
            subspace = np.array(jdata.S).reshape(6)
            local = subspace[3:] if np.linalg.norm(subspace[3:]) > 1e-12 else subspace[:3]
        direction = data.oMi[joint.id].rotation @ local
        axes.append(direction / np.linalg.norm(direction))
    return np.array(axes).reshape(-1, 3)
