"""Exceptions raised by mc-pin.

Every failure a user can cause (a bad robot file, bad data, a pose the robot
cannot reach, an unidentifiable parameter set) raises a subclass of
:class:`McPinError`.  The command line turns it into one line,
``mc-pin: error: <where>: <what> (<hint>)``, and exit status 2.  Any other
exception is a bug and keeps its traceback.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import numpy as np


class McPinError(Exception):
    """Base class of every mc-pin error.

    Attributes:
        where: The place of the fault: a file, ``file:row``, an element or a pose.
        what: What is wrong.
        hint: How to fix it, or an empty string.
    """

    def __init__(self, where: str, what: str, hint: str = "") -> None:
        self.where = str(where)
        self.what = what
        self.hint = hint
        super().__init__(str(self))

    def __str__(self) -> str:
        text = f"{self.where}: {self.what}" if self.where else self.what
        return f"{text} ({self.hint})" if self.hint else text


# --- robot description -------------------------------------------------------


class RobotFileError(McPinError):
    """A robot description cannot be read into a mechanism."""


class MissingFileError(RobotFileError):
    """A file that should exist does not."""


class MalformedXMLError(RobotFileError):
    """A robot file is not well-formed XML, or misses a required element or attribute."""


class UnknownFrameError(RobotFileError):
    """A closure, tool or parameter names a link or frame the model does not have."""


class UnknownJointError(RobotFileError):
    """A transmission or parameter names a joint the model does not have."""


class MultipleParentsError(RobotFileError):
    """A link is the child of two joints (Pinocchio would silently build a wrong model)."""


class ClosureTypeError(RobotFileError):
    """A loop closure type other than ``3d`` or ``6d``."""


class DegenerateRobotError(RobotFileError):
    """A robot nothing can be computed on: no movable joint, or none that moves the tool."""


class UnderdeterminedError(RobotFileError):
    """The actuators do not determine the arm joints."""


class OveractuatedError(RobotFileError):
    """The loops do not let the actuators move independently (fewer degrees of freedom than actuators)."""


# --- kinematics --------------------------------------------------------------


class KinematicsError(McPinError):
    """A kinematic computation has no trustworthy answer."""


class ConvergenceError(KinematicsError):
    """The closure solver did not reach its tolerance.

    Attributes:
        residual: The last residual norm (m and rad mixed, infinity norm).
        iterations: The number of iterations performed.
        q: The configuration where the solver stopped, when known.
    """

    def __init__(self, where: str, residual: float, iterations: int, hint: str = "") -> None:
        self.residual = float(residual)
        self.iterations = int(iterations)
        self.q: np.ndarray | None = None
        super().__init__(
            where,
            f"closure solver did not converge: residual {residual:.3g} after {iterations} iterations",
            hint,
        )


class NonFiniteInputError(KinematicsError):
    """A kinematics function was given NaN or infinite values."""


class NotIndependentError(KinematicsError):
    """The arm joints are not independent coordinates, so g^-1 is undefined."""


class WorkspaceError(KinematicsError):
    """A solution leaves the joint limits: the pose is outside the workspace."""


class SingularityError(KinematicsError):
    """A configuration is at or near a singularity of dg^-1/dj_v."""


class ActuatorLimitError(KinematicsError):
    """Actuator values beyond their limits."""


# --- parameters, data, estimation ------------------------------------------


class ParameterError(McPinError):
    """An unknown parameter name, glob or kind."""


class MeasurementError(McPinError):
    """A measurement file cannot be used."""


class IdentifiabilityError(McPinError):
    """The data cannot identify the requested parameters."""


class EstimationError(McPinError):
    """An estimation did not converge or gave no usable answer."""


class OutputError(McPinError):
    """An output cannot be written (for example it would overwrite an input)."""


class ReportError(McPinError):
    """A REPORT.json cannot be read or lacks what the page needs."""
