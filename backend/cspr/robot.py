"""Robot model of a cable-suspended parallel robot: geometry, platform, tension limits, winches, cables.

A robot is described by a TOML file ``<robots_dir>/<name>.toml`` (see ``shared/robots/cogiro.toml``), parsed
with :mod:`tomllib` and validated with pydantic; every problem is reported as a :class:`RobotConfigError` that
names the file and the offending key, e.g. ``cogiro.toml: missing key 'platform.mass_kg'``.

Conventions (the same as the C core, ``backend/core/include/cspr/kinematics.h``):

- pose ``q = [x, y, z, phi, theta, psi]`` [m, m, m, rad, rad, rad]: position of the platform origin p in the
  base frame and XYZ Euler angles, ``R = Rx(phi) Ry(theta) Rz(psi)``;
- ``a_i`` frame exit point in the base frame [m], ``b_i`` platform attachment point in the platform frame [m];
- cable vector ``l_i = a_i - (p + R b_i)``, length ``L_i = |l_i|``, unit vector ``u_i = l_i / L_i``
  (platform -> frame);
- wrench matrix ``W`` (6 x m), column i ``[u_i ; (R b_i) x u_i]``: ``W t`` is the wrench [N, N m] the cable
  tensions t [N] apply to the platform, moments about p. ``W = -J^T`` with ``J`` the Jacobian dL/dx.

The kinematics (:meth:`Robot.cable_lengths`, :meth:`Robot.wrench_matrix`) run in the C core ``cspr._core``.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Annotated, Any, Self

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, ValidationError, model_validator
from pydantic_core import PydanticCustomError

from cspr.errors import CoreStatusError, CsprError
from cspr.settings import get_settings

__all__ = [
    "M_MAX",
    "M_MIN",
    "CableParams",
    "KinematicsError",
    "Robot",
    "RobotConfigError",
    "WinchParams",
    "list_robots",
]

logger = logging.getLogger(__name__)

#: Number of cables a robot model may have (6 DOF needs at least 6; the C core holds at most 16).
M_MIN: int = 6
M_MAX: int = 16

#: Relative tolerance of the inertia symmetry check [-].
_SYMMETRY_RTOL: float = 1e-9

FloatArray = NDArray[np.float64]


class RobotConfigError(CsprError, ValueError):
    """A robot model file is missing, unreadable or invalid.

    Attributes:
        path: the file concerned (None when no file was found).
        problems: one human-readable sentence per problem, each naming the offending key.
    """

    def __init__(self, message: str, path: Path | None = None, problems: Sequence[str] = ()) -> None:
        super().__init__(message)
        self.path = path
        self.problems = list(problems) or [message]


class KinematicsError(CoreStatusError, ValueError):
    """The C core refused a kinematics call: ``code`` (also ``status``) is its status code (3 invalid input,
    8 degenerate geometry), ``name`` and ``message`` the core's; the text adds the robot and the pose."""

    def __init__(self, message: str, status: int) -> None:
        super().__init__(status, text=message)

    @property
    def status(self) -> int:
        """The core's status code (the older name of ``code``)."""
        return self.code


# ---------------------------------------------------------------------------------------------------------
# Checks shared by the file loader (TOML key names) and by Robot.__post_init__ (attribute names).
# Each returns a list of problem sentences, empty when all is well.
# ---------------------------------------------------------------------------------------------------------


def _num(value: float) -> str:
    """Shortest round-trip text of a number (no numpy scalar repr)."""
    return repr(float(value))


def _check_points(rows: Sequence[Sequence[float]], key: str) -> list[str]:
    """Every row has 3 coordinates."""
    return [
        f"{key}[{i}] has {len(row)} coordinates, expected 3 (x, y, z)" for i, row in enumerate(rows) if len(row) != 3
    ]


def _check_cable_count(m_frame: int, m_platform: int, frame_key: str, platform_key: str) -> list[str]:
    """Frame and platform point counts agree and lie in [M_MIN, M_MAX]."""
    problems = []
    if m_frame != m_platform:
        problems.append(
            f"{frame_key} has {m_frame} points but {platform_key} has {m_platform}; there must be one of each per cable"
        )
    if not M_MIN <= m_frame <= M_MAX:
        problems.append(f"{frame_key} has {m_frame} points (cables), expected {M_MIN} to {M_MAX}")
    return problems


def _check_inertia(inertia: FloatArray, key: str) -> list[str]:
    """A 3 x 3 symmetric positive definite matrix."""
    if inertia.shape != (3, 3):
        return [f"{key} must be a 3 x 3 matrix, got shape {inertia.shape}"]
    scale = max(1.0, float(np.max(np.abs(inertia))))
    asym = np.abs(inertia - inertia.T)
    if np.any(asym > _SYMMETRY_RTOL * scale):
        i, j = np.unravel_index(int(np.argmax(asym)), asym.shape)
        return [f"{key} is not symmetric: [{i}][{j}] = {_num(inertia[i, j])} but [{j}][{i}] = {_num(inertia[j, i])}"]
    eig = np.linalg.eigvalsh(inertia)
    if eig[0] <= 0.0:
        return [f"{key} is not positive definite (eigenvalues {np.round(eig, 6).tolist()} kg m^2)"]
    return []


def _broadcast_tension(values: ArrayLike, m: int, key: str) -> tuple[FloatArray | None, list[str]]:
    """A number or m numbers -> an (m,) array; (None, problems) if the length is wrong."""
    arr = np.array(values, dtype=np.float64).reshape(-1)
    if arr.size == 1:
        return np.full(m, arr[0]), []
    if arr.size != m:
        return None, [f"{key} has {arr.size} values, expected a number or a list of m = {m} (one per cable)"]
    return arr, []


def _per_cable(bad: NDArray[np.bool_], *values: FloatArray) -> str:
    """'cable 5: 6000.0' or, when every failing cable has the same values, 'cables 0, 1, 2: 6000.0'."""
    idx = np.flatnonzero(bad)
    rows = {tuple(_num(v[i]) for v in values) for i in idx}
    if len(idx) == 1 or len(rows) > 1:
        return "; ".join(f"cable {i}: " + " / ".join(_num(v[i]) for v in values) for i in idx)
    return f"cables {', '.join(str(i) for i in idx)}: " + " / ".join(rows.pop())


def _check_tensions(t_min: FloatArray, t_max: FloatArray, key_min: str, key_max: str) -> list[str]:
    """0 <= t_min < t_max, per cable (0-based cable index, the order of the point lists)."""
    problems = []
    negative = t_min < 0.0
    if np.any(negative):
        problems.append(f"{key_min} is negative (cables cannot push) for {_per_cable(negative, t_min)} N")
    crossed = t_min >= t_max
    if np.any(crossed):
        problems.append(f"{key_min} >= {key_max} for {_per_cable(crossed, t_min, t_max)} N (t_min / t_max)")
    return problems


def _check_pose_limits(q_min: FloatArray, q_max: FloatArray, key_min: str, key_max: str) -> list[str]:
    """Two (6,) vectors with q_min < q_max component-wise."""
    problems = [
        f"{key} has {v.size} values, expected 6 (x, y, z [m], phi, theta, psi [rad])"
        for key, v in ((key_min, q_min), (key_max, q_max))
        if v.shape != (6,)
    ]
    if problems:
        return problems
    return [
        f"{key_min}[{k}] >= {key_max}[{k}]: {_num(q_min[k])} >= {_num(q_max[k])}"
        for k in np.flatnonzero(q_min >= q_max)
    ]


def _check_length_limits(l_min: float, l_max: float, key_min: str, key_max: str) -> list[str]:
    """0 <= l_min < l_max."""
    problems = []
    if l_min < 0.0:
        problems.append(f"{key_min} is negative: {_num(l_min)} m")
    if l_min >= l_max:
        problems.append(f"{key_min} >= {key_max}: {_num(l_min)} m >= {_num(l_max)} m")
    return problems


# ---------------------------------------------------------------------------------------------------------
# File schema (pydantic). Keys carry their unit as a suffix, as in the TOML file.
# ---------------------------------------------------------------------------------------------------------

#: A finite number (TOML integers are accepted, strings and booleans are not).
Finite = Annotated[float, Field(strict=True, allow_inf_nan=False)]
Positive = Annotated[float, Field(strict=True, allow_inf_nan=False, gt=0.0)]
NonNegative = Annotated[float, Field(strict=True, allow_inf_nan=False, ge=0.0)]


def _number_to_list(value: Any) -> Any:
    """Let a tension limit be a single number (all cables) as well as a per-cable list."""
    if isinstance(value, int | float) and not isinstance(value, bool):
        if not math.isfinite(value):  # report it on the key itself, not on a list element [0]
            raise PydanticCustomError("finite_number", "Input should be a finite number")
        return [value]
    return value


#: A tension limit [N]: one number for all cables or a list of m numbers.
TensionSpec = Annotated[list[Finite], BeforeValidator(_number_to_list)]


class _Table(BaseModel):
    """Base of every table of the file: unknown keys are errors, values are immutable."""

    model_config = ConfigDict(extra="forbid", frozen=True)


class WinchParams(_Table):
    """Winch (motor + transmission + drum) of each cable; the same for all cables."""

    motor: str = ""  # motor model, free text
    transmission: str = ""  # transmission, free text
    gear_ratio: Positive  # motor turns per drum turn [-]
    drum_radius_m: Positive  # drum pitch radius [m]
    drum_thread_pitch_m: NonNegative = 0.0  # axial pitch of the threaded drum [m] (0: plain drum)
    inertia_motor_side_kgm2: NonNegative  # motor+belt+drum referred to the motor shaft [kg m^2]
    inertia_drum_side_kgm2: NonNegative  # the same set referred to the drum shaft [kg m^2] (not additive)
    viscous_friction_Nms_per_rad: NonNegative  # noqa: N815  # viscous friction, motor side [N m s/rad]
    dry_friction_Nm: NonNegative  # noqa: N815  # dry (Coulomb) friction, motor side [N m]
    torque_max_Nm: Positive = 120.0  # noqa: N815  # motor torque limit [N m]
    encoder_counts_per_rev: NonNegative = 0.0  # motor encoder resolution [counts/rev] (0: ideal)

    @property
    def cable_per_motor_radian(self) -> float:
        """Cable length paid out per motor radian [m/rad], eq. (17) of the 2013 paper:
        ``sqrt((2 pi r)^2 + pitch^2) / (2 pi gear_ratio)``."""
        turn = math.hypot(2.0 * math.pi * self.drum_radius_m, self.drum_thread_pitch_m)
        return turn / (2.0 * math.pi * self.gear_ratio)


class CableParams(_Table):
    """Cable properties; the same for all cables."""

    construction: str = ""  # free text, e.g. the standard
    diameter_m: Positive  # nominal diameter [m]
    linear_density_kg_per_m: Positive  # mass per length [kg/m]
    cross_section_m2: Positive  # metallic cross section [m^2]
    damping_ratio: NonNegative = 0.05  # axial damping, fraction of critical (cable + platform mass share) [-]
    youngs_modulus_Pa: Positive  # noqa: N815  # Young's modulus [Pa]
    breaking_force_N: Positive  # noqa: N815  # minimum breaking force [N]

    @property
    def axial_stiffness_N(self) -> float:
        """E A [N]: the stiffness of a cable of length L is E A / L [N/m]."""
        return self.youngs_modulus_Pa * self.cross_section_m2


class _PlatformTable(_Table):
    mass_kg: Positive  # [kg]
    com_m: list[Finite]  # centre of mass in the platform frame [m]
    inertia_kgm2: list[list[Finite]]  # I_G about the COM, platform-frame axes [kg m^2]


class _TensionTable(_Table):
    t_min_N: TensionSpec  # noqa: N815  # [N]
    t_max_N: TensionSpec  # noqa: N815  # [N]
    rated_t_max_N: TensionSpec | None = None  # noqa: N815  # job planning / payload rating limit [N]; default t_max


class _WorkspaceTable(_Table):
    q_min: list[Finite]  # [m, m, m, rad, rad, rad]
    q_max: list[Finite]  # [m, m, m, rad, rad, rad]
    min_cable_length_m: NonNegative  # [m]
    max_cable_length_m: Positive  # [m]


class _RobotFile(_Table):
    """The whole robot model file; cross-field checks in :meth:`_check`."""

    name: str
    description: str = ""
    frame_points_m: list[list[Finite]]  # A_i in the base frame [m]
    platform_points_m: list[list[Finite]]  # B_i in the platform frame [m]
    platform: _PlatformTable
    tension: _TensionTable
    winch: WinchParams
    cable: CableParams
    workspace: _WorkspaceTable
    #: CAN drives; validated by cspr.drives.config.load_drives_config when the drives are used.
    drives: dict[str, Any] | None = None

    @model_validator(mode="after")
    def _check(self) -> Self:
        """Shapes, counts and physical consistency; all problems at once, each naming its key."""
        problems = _check_points(self.frame_points_m, "frame_points_m")
        problems += _check_points(self.platform_points_m, "platform_points_m")
        m = len(self.frame_points_m)
        problems += _check_cable_count(m, len(self.platform_points_m), "frame_points_m", "platform_points_m")
        pf = self.platform
        if len(pf.com_m) != 3:
            problems.append(f"platform.com_m has {len(pf.com_m)} values, expected 3 (x, y, z)")
        rows = pf.inertia_kgm2
        if len(rows) != 3 or any(len(r) != 3 for r in rows):
            problems.append(
                f"platform.inertia_kgm2 must be a 3 x 3 matrix, got rows of lengths {[len(r) for r in rows]}"
            )
        else:
            problems += _check_inertia(np.array(rows, dtype=np.float64), "platform.inertia_kgm2")
        t_min, p_min = _broadcast_tension(self.tension.t_min_N, m, "tension.t_min_N")
        t_max, p_max = _broadcast_tension(self.tension.t_max_N, m, "tension.t_max_N")
        problems += p_min + p_max
        if t_min is not None and t_max is not None:
            problems += _check_tensions(t_min, t_max, "tension.t_min_N", "tension.t_max_N")
            if self.tension.rated_t_max_N is not None:
                rated, p_rated = _broadcast_tension(self.tension.rated_t_max_N, m, "tension.rated_t_max_N")
                problems += p_rated
                if rated is not None:
                    problems += _check_tensions(t_min, rated, "tension.t_min_N", "tension.rated_t_max_N")
                    over = rated > t_max
                    if np.any(over):
                        problems.append(
                            f"tension.rated_t_max_N > tension.t_max_N for {_per_cable(over, rated, t_max)} N"
                        )
        ws = self.workspace
        problems += _check_pose_limits(
            np.array(ws.q_min, dtype=np.float64),
            np.array(ws.q_max, dtype=np.float64),
            "workspace.q_min",
            "workspace.q_max",
        )
        problems += _check_length_limits(
            ws.min_cable_length_m,
            ws.max_cable_length_m,
            "workspace.min_cable_length_m",
            "workspace.max_cable_length_m",
        )
        if problems:
            raise ValueError("; ".join(problems))
        return self


def _dotted(loc: Sequence[int | str]) -> str:
    """('platform', 'mass_kg') -> 'platform.mass_kg'; ('frame_points_m', 3, 1) -> 'frame_points_m[3][1]'."""
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += f".{part}" if out else str(part)
    return out


def _describe(error: Any) -> list[str]:
    """One pydantic error (an ErrorDetails dict) -> problem sentences naming the dotted key."""
    kind: str = error["type"]
    key = _dotted(error["loc"])
    value = error.get("input")
    ctx = error.get("ctx") or {}
    if kind == "value_error":  # our own cross-field checks: already complete sentences
        text = str(ctx.get("error", error["msg"]))
        return [f"{key}: {p}" if key else p for p in text.split("; ")]
    if kind == "missing":
        return [f"missing key '{key}'"]
    if kind == "extra_forbidden":
        return [f"unknown key '{key}'"]
    if kind == "finite_number":
        return [f"{key} is not finite (got {value!r})"]
    if kind in ("float_type", "float_parsing", "int_type"):
        return [f"{key} must be a number, got {type(value).__name__} {value!r}"]
    if kind == "list_type":
        return [f"{key} must be a list, got {type(value).__name__} {value!r}"]
    if kind == "string_type":
        return [f"{key} must be a string, got {type(value).__name__} {value!r}"]
    if kind in ("model_type", "model_attributes_type", "dict_type"):
        return [f"{key} must be a table, got {type(value).__name__} {value!r}"]
    bounds = {"greater_than": ">", "greater_than_equal": ">=", "less_than": "<", "less_than_equal": "<="}
    if kind in bounds:
        limit = next(iter(ctx.values()), "?")
        return [f"{key} must be {bounds[kind]} {limit}, got {value!r}"]
    return [f"{key}: {error['msg']} (got {value!r})"]


# ---------------------------------------------------------------------------------------------------------
# The robot
# ---------------------------------------------------------------------------------------------------------


def _frozen_array(value: ArrayLike, shape: tuple[int, ...], name: str) -> FloatArray:
    """A read-only C-contiguous float64 copy of ``value`` with the given shape and finite entries (ValueError
    if not); the C core reads such arrays directly."""
    arr = np.array(value, dtype=np.float64, order="C")
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} has non-finite entries: {arr.tolist()}")
    arr.setflags(write=False)
    return arr


def _scalar(value: float, name: str) -> float:
    """A finite float (ValueError if not)."""
    out = float(value)
    if not math.isfinite(out):
        raise ValueError(f"{name} is not finite: {value!r}")
    return out


@dataclasses.dataclass(frozen=True, eq=False, repr=False)
class Robot:
    """An immutable robot model. Arrays are read-only float64; cable index i = row i of the point arrays.

    Build one with :meth:`Robot.load`; derive variants with :meth:`with_mass`. Construction validates every
    field (ValueError on a wrong shape, a non-finite value or an inconsistent limit).
    """

    name: str  # robot name (the file's ``name``)
    frame_points: FloatArray  # (m, 3) A_i, frame exit points in the base frame [m]
    platform_points: FloatArray  # (m, 3) B_i, attachment points in the platform frame [m]
    mass: float  # platform mass [kg]
    com: FloatArray  # (3,) platform centre of mass in the platform frame [m]
    inertia: FloatArray  # (3, 3) inertia about the COM, platform-frame axes [kg m^2]
    t_min: FloatArray  # (m,) minimum cable tensions [N] (a number is broadcast)
    t_max: FloatArray  # (m,) maximum cable tensions [N] (a number is broadcast)
    winch: WinchParams  # winch parameters (all cables)
    cable: CableParams  # cable parameters (all cables)
    pose_min: FloatArray  # (6,) lower pose limits [m, m, m, rad, rad, rad]
    pose_max: FloatArray  # (6,) upper pose limits [m, m, m, rad, rad, rad]
    cable_length_min: float  # [m]
    cable_length_max: float  # [m]
    source_path: Path | None = None  # the TOML file it was loaded from
    description: str = ""  # free text
    #: (m,) rated maximum tensions [N] for job planning and the payload rating (t_min < rated <= t_max): a planned
    #: pose must be statically feasible within [t_min, rated], which keeps a reserve in the feasible set for
    #: dynamics, disturbances and feedback (the controller's centroid may still lie above it). None: t_max.
    t_max_rated: FloatArray | None = None

    def __post_init__(self) -> None:
        """Normalise every field to its documented type and shape and check consistency."""
        put = object.__setattr__  # the dataclass is frozen
        a = np.array(self.frame_points, dtype=np.float64)
        b = np.array(self.platform_points, dtype=np.float64)
        if a.ndim != 2 or a.shape[1] != 3:
            raise ValueError(f"frame_points must have shape (m, 3), got {a.shape}")
        if b.ndim != 2 or b.shape[1] != 3:
            raise ValueError(f"platform_points must have shape (m, 3), got {b.shape}")
        problems = _check_cable_count(a.shape[0], b.shape[0], "frame_points", "platform_points")
        if problems:
            raise ValueError("; ".join(problems))
        m = a.shape[0]
        put(self, "frame_points", _frozen_array(a, (m, 3), "frame_points"))
        put(self, "platform_points", _frozen_array(b, (m, 3), "platform_points"))
        put(self, "mass", _scalar(self.mass, "mass"))
        if self.mass <= 0.0:
            raise ValueError(f"mass must be > 0 kg, got {self.mass!r}")
        put(self, "com", _frozen_array(self.com, (3,), "com"))
        put(self, "inertia", _frozen_array(self.inertia, (3, 3), "inertia"))
        problems = _check_inertia(self.inertia, "inertia")
        t_min, p_min = _broadcast_tension(self.t_min, m, "t_min")
        t_max, p_max = _broadcast_tension(self.t_max, m, "t_max")
        problems += p_min + p_max
        if problems:
            raise ValueError("; ".join(problems))
        assert t_min is not None and t_max is not None
        put(self, "t_min", _frozen_array(t_min, (m,), "t_min"))
        put(self, "t_max", _frozen_array(t_max, (m,), "t_max"))
        put(self, "pose_min", _frozen_array(self.pose_min, (6,), "pose_min"))
        put(self, "pose_max", _frozen_array(self.pose_max, (6,), "pose_max"))
        put(self, "cable_length_min", _scalar(self.cable_length_min, "cable_length_min"))
        put(self, "cable_length_max", _scalar(self.cable_length_max, "cable_length_max"))
        problems = _check_tensions(self.t_min, self.t_max, "t_min", "t_max")
        rated_in = self.t_max if self.t_max_rated is None else self.t_max_rated
        rated, p_rated = _broadcast_tension(rated_in, m, "t_max_rated")
        problems += p_rated
        if rated is not None:
            put(self, "t_max_rated", _frozen_array(rated, (m,), "t_max_rated"))
            bad = (self.t_max_rated <= self.t_min) | (self.t_max_rated > self.t_max)
            if np.any(bad):
                problems.append(
                    "t_max_rated must lie in (t_min, t_max] for "
                    f"{_per_cable(bad, self.t_min, self.t_max_rated, self.t_max)} N (t_min / t_max_rated / t_max)"
                )
        problems += _check_pose_limits(self.pose_min, self.pose_max, "pose_min", "pose_max")
        problems += _check_length_limits(
            self.cable_length_min, self.cable_length_max, "cable_length_min", "cable_length_max"
        )
        if problems:
            raise ValueError("; ".join(problems))
        if self.source_path is not None:
            put(self, "source_path", Path(self.source_path))
        if np.any(self.t_max > self.cable.breaking_force_N):
            logger.warning(
                "robot %s: t_max (up to %g N) exceeds the cable breaking force %g N",
                self.name,
                float(np.max(self.t_max)),
                self.cable.breaking_force_N,
            )

    def __repr__(self) -> str:
        """Short summary (the arrays are long)."""
        src = f", source_path={str(self.source_path)!r}" if self.source_path else ""
        return f"Robot(name={self.name!r}, m={self.m}, mass={self.mass!r} kg{src})"

    # ----- construction ------------------------------------------------------------------------------------

    @classmethod
    def load(cls, name_or_path: str | Path, robots_dir: Path | None = None) -> Robot:
        """Load a robot model.

        Args:
            name_or_path: a robot name (looked up as ``<robots_dir>/<name>.toml``), or a path to a TOML file
                (a ``Path``, an existing file, or a string ending in ``.toml``).
            robots_dir: where names are looked up; default ``get_settings().robots_dir``
                (env ``CSPR_ROBOTS_DIR``).

        Raises:
            RobotConfigError: unknown name (the message lists the available ones), unreadable file, invalid
                TOML, or invalid content (the message names the file and each offending key).
        """
        path = _resolve(name_or_path, robots_dir)
        try:
            with path.open("rb") as fh:
                raw = tomllib.load(fh)
        except tomllib.TOMLDecodeError as exc:
            raise RobotConfigError(f"{path.name}: invalid TOML: {exc}", path) from exc
        except OSError as exc:
            raise RobotConfigError(f"{path.name}: cannot read {path}: {exc}", path) from exc
        try:
            spec = _RobotFile.model_validate(raw)
        except ValidationError as exc:
            problems = [p for err in exc.errors() for p in _describe(err)]
            raise RobotConfigError(f"{path.name}: " + "; ".join(problems), path, problems) from None
        robot = cls._from_spec(spec, path)
        logger.info("loaded robot %r (m=%d, mass %g kg) from %s", robot.name, robot.m, robot.mass, path)
        return robot

    @classmethod
    def _from_spec(cls, spec: _RobotFile, path: Path) -> Robot:
        """Build the robot from a validated file."""
        return cls(
            name=spec.name,
            frame_points=np.array(spec.frame_points_m, dtype=np.float64),
            platform_points=np.array(spec.platform_points_m, dtype=np.float64),
            mass=spec.platform.mass_kg,
            com=np.array(spec.platform.com_m, dtype=np.float64),
            inertia=np.array(spec.platform.inertia_kgm2, dtype=np.float64),
            t_min=np.array(spec.tension.t_min_N, dtype=np.float64),
            t_max=np.array(spec.tension.t_max_N, dtype=np.float64),
            winch=spec.winch,
            cable=spec.cable,
            pose_min=np.array(spec.workspace.q_min, dtype=np.float64),
            pose_max=np.array(spec.workspace.q_max, dtype=np.float64),
            cable_length_min=spec.workspace.min_cable_length_m,
            cable_length_max=spec.workspace.max_cable_length_m,
            source_path=path,
            description=spec.description,
            t_max_rated=None if spec.tension.rated_t_max_N is None else np.array(spec.tension.rated_t_max_N),
        )

    def with_mass(
        self,
        mass: float | None = None,
        com: ArrayLike | None = None,
        t_min: ArrayLike | None = None,
        t_max: ArrayLike | None = None,
        inertia: ArrayLike | None = None,
    ) -> Robot:
        """A copy with other platform or tension parameters (None keeps the current value).

        E.g. the 2013 paper's platform and Fig. 1 limits: ``robot.with_mass(40.9, t_min=10.0, t_max=1000.0)``.
        The inertia is NOT rescaled with the mass; pass ``inertia`` to change it.

        Args:
            mass: platform mass [kg].
            com: (3,) centre of mass in the platform frame [m].
            t_min: minimum tensions [N], a number or (m,).
            t_max: maximum tensions [N], a number or (m,).
            inertia: (3, 3) inertia about the COM [kg m^2].

        Raises:
            ValueError: invalid values (same checks as construction).
        """
        changes: dict[str, Any] = {
            key: value
            for key, value in (
                ("mass", mass),
                ("com", com),
                ("t_min", t_min),
                ("t_max", t_max),
                ("inertia", inertia),
            )
            if value is not None
        }
        if t_min is not None or t_max is not None:
            # the rated limit stays within (t_min, t_max]: lowered with t_max; no derating left (= t_max) when the
            # new t_min reaches it
            new_min = np.broadcast_to(np.asarray(self.t_min if t_min is None else t_min, dtype=np.float64), (self.m,))
            new_max = np.broadcast_to(np.asarray(self.t_max if t_max is None else t_max, dtype=np.float64), (self.m,))
            rated = np.minimum(np.asarray(self.t_max_rated), new_max)
            changes["t_max_rated"] = np.where(rated <= new_min, new_max, rated)
        robot = dataclasses.replace(self, **changes)
        logger.debug("robot %r: derived copy with %s", self.name, sorted(changes))
        return robot

    def rated(self) -> Robot:
        """The planning model: a copy whose ``t_max`` is the rated limit ``t_max_rated``.

        The job service checks planned paths and finds payload limits with it: an accepted pose can be held with
        every cable at most ``t_max_rated``, a reserve within ``[t_min, t_max]`` for the dynamics, disturbances
        and the feedback. It does not bound the tensions the controller picks (its centroid on the full range).
        """
        if np.array_equal(self.t_max_rated, self.t_max):
            return self
        return dataclasses.replace(self, t_max=self.t_max_rated, t_max_rated=self.t_max_rated)

    # ----- properties --------------------------------------------------------------------------------------

    @property
    def m(self) -> int:
        """Number of cables."""
        return int(self.frame_points.shape[0])

    # ----- kinematics --------------------------------------------------------------------------------------

    @staticmethod
    def rotation(pose: ArrayLike) -> FloatArray:
        """Rotation matrix R = Rx(phi) Ry(theta) Rz(psi) (XYZ Euler angles) of a pose.

        Args:
            pose: (6,) [x, y, z, phi, theta, psi] [m, rad], or just (3,) [phi, theta, psi] [rad].

        Returns:
            (3, 3) rotation from the platform frame to the base frame.
        """
        q = np.asarray(pose, dtype=np.float64)
        if q.shape not in ((6,), (3,)):
            raise ValueError(f"pose must have shape (6,) or (3,) (angles only), got {q.shape}")
        if not np.all(np.isfinite(q)):
            raise ValueError(f"pose has non-finite values: {q.tolist()}")
        phi, theta, psi = q[-3:]
        cx, sx = math.cos(phi), math.sin(phi)
        cy, sy = math.cos(theta), math.sin(theta)
        cz, sz = math.cos(psi), math.sin(psi)
        return np.array(
            [
                [cy * cz, -cy * sz, sy],
                [cx * sz + sx * sy * cz, cx * cz - sx * sy * sz, -sx * cy],
                [sx * sz - cx * sy * cz, sx * cz + cx * sy * sz, cx * cy],
            ]
        )

    def wrench_and_lengths(self, pose: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Wrench matrix W (6, m) and cable lengths L (m,) [m] at a pose, from one C core call.

        Args:
            pose: (6,) [x, y, z, phi, theta, psi] [m, rad].

        Raises:
            ValueError: pose of wrong shape or with non-finite values.
            KinematicsError (a ValueError): the core's status was not 0 (e.g. a cable of zero length).
        """
        q = _check_pose(pose)
        from cspr import _core  # the C extension; imported here so that models load without it

        W = np.empty((6, self.m), dtype=np.float64)
        L = np.empty(self.m, dtype=np.float64)
        status = int(_core.wrench_matrix(self.frame_points, self.platform_points, q, W, L))
        if status != 0:
            raise KinematicsError(
                f"{_core.status_message(status)} (status {status}, robot {self.name!r}, pose {q.tolist()})",
                status,
            )
        return W, L

    def wrench_matrix(self, pose: ArrayLike) -> FloatArray:
        """Wrench matrix W (6, m) at a pose: column i = [u_i ; (R b_i) x u_i], moments about the platform
        origin, so that W t [N, N m] is the wrench of the tensions t [N] on the platform (C core).

        Args:
            pose: (6,) [x, y, z, phi, theta, psi] [m, rad].

        Raises:
            ValueError: bad pose or core status != 0 (see :meth:`wrench_and_lengths`).
        """
        return self.wrench_and_lengths(pose)[0]

    def cable_lengths(self, pose: ArrayLike) -> FloatArray:
        """Cable lengths L_i = |a_i - (p + R b_i)| (m,) [m] at a pose (C core).

        Args:
            pose: (6,) [x, y, z, phi, theta, psi] [m, rad].

        Raises:
            ValueError: bad pose or core status != 0 (see :meth:`wrench_and_lengths`).
        """
        return self.wrench_and_lengths(pose)[1]

    def static_wrench(
        self,
        pose: ArrayLike,
        payload_mass: float = 0.0,
        payload_com: ArrayLike | None = None,
        gravity: ArrayLike = (0.0, 0.0, -9.81),
    ) -> FloatArray:
        """The wrench f (6,) [N, N m] the cables must apply for static equilibrium at a pose: ``W t = f``.

        ``f = -w_g`` with ``w_g = [M g ; (R c) x M g]``, moments about the platform origin, ``M = mass +
        payload_mass`` and ``c`` the combined centre of mass in the platform frame.

        Args:
            pose: (6,) [x, y, z, phi, theta, psi] [m, rad].
            payload_mass: mass rigidly attached to the platform [kg], >= 0.
            payload_com: (3,) payload centre of mass in the platform frame [m]; default the platform COM.
            gravity: (3,) gravity vector in the base frame [m/s^2].
        """
        q = _check_pose(pose)
        g = _frozen_array(gravity, (3,), "gravity")
        pm = _scalar(payload_mass, "payload_mass")
        if pm < 0.0:
            raise ValueError(f"payload_mass must be >= 0 kg, got {payload_mass!r}")
        total = self.mass + pm
        if payload_com is None:
            c = self.com
        else:
            pc = _frozen_array(payload_com, (3,), "payload_com")
            c = (self.mass * self.com + pm * pc) / total
        force = total * g
        moment = np.cross(self.rotation(q) @ c, force)
        return -np.concatenate([force, moment])


def _check_pose(pose: ArrayLike) -> FloatArray:
    """A fresh C-contiguous (6,) float64 copy of a finite pose (ValueError if not)."""
    q = np.array(pose, dtype=np.float64, order="C")
    if q.shape != (6,):
        raise ValueError(f"pose must have shape (6,) [x, y, z, phi, theta, psi], got {q.shape}")
    if not np.all(np.isfinite(q)):
        raise ValueError(f"pose has non-finite values: {q.tolist()}")
    return q


def _robots_dir(robots_dir: Path | None) -> Path:
    """The given folder or the configured one."""
    return Path(robots_dir) if robots_dir is not None else get_settings().robots_dir


def list_robots(robots_dir: Path | None = None) -> list[str]:
    """Names of the robot models available (``<name>.toml`` files in the robots folder), sorted.

    Args:
        robots_dir: folder to list; default ``get_settings().robots_dir``.
    """
    folder = _robots_dir(robots_dir)
    if not folder.is_dir():
        return []
    return sorted(p.stem for p in folder.glob("*.toml") if p.is_file())


def _resolve(name_or_path: str | Path, robots_dir: Path | None) -> Path:
    """Map a robot name or a file path to the TOML file (RobotConfigError if there is none)."""
    candidate = Path(name_or_path)
    is_path = (
        isinstance(name_or_path, Path) or candidate.suffix == ".toml" or candidate.is_file() or len(candidate.parts) > 1
    )
    if is_path:
        if not candidate.is_file():
            raise RobotConfigError(f"{candidate.name}: no such robot model file: {candidate}", candidate)
        return candidate
    folder = _robots_dir(robots_dir)
    path = folder / f"{name_or_path}.toml"
    if not path.is_file():
        available = list_robots(folder)
        listed = ", ".join(available) if available else "none"
        raise RobotConfigError(f"unknown robot {str(name_or_path)!r}; available in {folder}: {listed}")
    return path
