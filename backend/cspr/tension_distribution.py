"""Tension distribution: the Pythonic layer over the C core (``cspr._core``).

Find cable tensions ``t`` [N] with ``W t = f`` and ``t_min <= t <= t_max``:

- ``"centroid"``: the reference paper's method (Lamaury & Gouttefarde, Section II). ``t = t_p + N λ_c``, with
  ``t_p = W⁺ f``, ``N`` an orthonormal basis of null(W) and ``λ_c`` the area centroid of the feasible polygon
  (4), found by walking its vertices (11)-(13) and applying (14)-(15). m = 8 only. Warm-started along
  trajectories by :class:`TensionDistributor` and :func:`distribute_batch`.
- ``"enumeration"``: the baseline of Mikelsons et al. (all 2 × 2 crossings, triangulated centroid); same answer.
- ``"closed_form"``: Pott's ``t = t_m + W⁺ (f − W t_m)``; any m ≥ 6, ``"bounds_violated"`` when out of the box.

Wrong shapes or dtypes raise :class:`ValueError`; everything the core can judge (non-finite values,
``t_min >= t_max``, infeasible wrenches, singular poses) comes back as a status, never as an exception.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Literal, get_args

import numpy as np
import numpy.typing as npt

from cspr import _core
from cspr.errors import CoreStatusError

Method = Literal["centroid", "enumeration", "closed_form"]
#: The methods, in the C core's enum order (cspr_td_method): method code i is ``METHODS[i]``.
METHODS: tuple[str, ...] = tuple(_core.names()["td_methods"])
_METHODS: dict[str, int] = {name: code for code, name in enumerate(METHODS)}
assert set(get_args(Method)) == set(METHODS), f"Method {get_args(Method)} != the C core's methods {METHODS}"
DOF = 6


class TDStatus(enum.IntEnum):
    """Status codes of the C core (``cspr/status.h``)."""

    OK = 0
    DEGENERATE = 1
    INFEASIBLE = 2
    INVALID_INPUT = 3
    RANK_DEFICIENT = 4
    UNSUPPORTED = 5
    ITERATION_LIMIT = 6
    BOUNDS_VIOLATED = 7
    DEGENERATE_GEOMETRY = 8

    @property
    def label(self) -> str:
        """Short machine name, e.g. ``"infeasible"``."""
        return _core.status_name(int(self))

    @property
    def message(self) -> str:
        """Human sentence from the core's message table."""
        return _core.status_message(int(self))

    @property
    def is_success(self) -> bool:
        """True when the tensions may be used (``ok`` or ``degenerate``)."""
        return self in (TDStatus.OK, TDStatus.DEGENERATE)


class CoreError(CoreStatusError):
    """A failure reported by the C core's tension distribution or workspace grid (a
    :class:`cspr.errors.CoreStatusError`): ``code``, ``name``, ``message``, and ``status`` as a :class:`TDStatus`."""

    def __init__(self, status: int, context: str = "") -> None:
        super().__init__(int(status), context=context)

    @property
    def status(self) -> TDStatus:
        """The status as a :class:`TDStatus`."""
        return TDStatus(self.code)


@dataclass(frozen=True)
class TDResult:
    """One tension distribution. Lambda-plane quantities are in the basis ``N`` returned here."""

    status_code: int
    tensions: np.ndarray | None  # (m,) [N]; None unless ok/degenerate
    t_p: np.ndarray  # (m,) particular solution W⁺ f [N]
    N: np.ndarray  # (m, 2) orthonormal nullspace basis (zeros for closed_form)
    vertices: np.ndarray  # (k, 2) feasible polygon, counter-clockwise [N]
    vertex_lines: np.ndarray  # (k, 2) half-plane ids: 2i = "t_i <= t_max", 2i+1 = "t_i >= t_min"
    centroid: np.ndarray | None  # (2,) λ_c [N]
    area: float  # polygon area [N²]
    margin_lambda: float  # distance of λ_c to the nearest edge line [N]
    margin_tension: float  # min over cables of the distance of t to its bounds [N]
    iterations: int  # walk steps (centroid) or crossings tested (enumeration)
    warm_started: bool  # first vertex taken from the previous call's vertices
    compute_ns: int  # wall time of the C call [ns]

    @property
    def status(self) -> str:
        """Short status name: "ok", "degenerate", "infeasible", "invalid_input", ..."""
        return _core.status_name(self.status_code)

    @property
    def message(self) -> str:
        """Human-readable explanation of the status."""
        return _core.status_message(self.status_code)

    @property
    def ok(self) -> bool:
        """True when ``tensions`` is admissible (status ok or degenerate)."""
        return TDStatus(self.status_code).is_success

    def raise_for_status(self) -> TDResult:
        """Return self if ok, else raise :class:`CoreError`."""
        if not self.ok:
            raise CoreError(self.status_code, "tension distribution")
        return self


@dataclass(frozen=True)
class TDBatchResult:
    """Tension distributions of K problems solved in order (warm-started)."""

    tensions: np.ndarray  # (K, m) [N]; rows of failed problems are NaN (see status)
    status: np.ndarray  # (K,) int32 status codes
    compute_ns: np.ndarray  # (K,) int64 [ns]

    @property
    def ok(self) -> np.ndarray:
        """(K,) bool: problems whose tensions are admissible."""
        return (self.status == TDStatus.OK) | (self.status == TDStatus.DEGENERATE)


def _real_array(name: str, value: npt.ArrayLike) -> np.ndarray:
    """Convert to a C-contiguous float64 array, refusing non-numeric and complex input with a clear error."""
    try:
        arr = np.asarray(value)
    except Exception as exc:  # ragged lists and the like
        raise ValueError(f"{name}: cannot be read as a numeric array ({exc})") from exc
    if arr.dtype == np.bool_ or not (np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating)):
        raise ValueError(f"{name}: expected real numbers, got dtype {arr.dtype}")
    return np.array(arr, dtype=np.float64, order="C")  # (ascontiguousarray would turn 0-d into 1-d)


def _method_code(method: str) -> int:
    try:
        return _METHODS[method]
    except (KeyError, TypeError):
        raise ValueError(f"method: expected one of {sorted(_METHODS)}, got {method!r}") from None


def _bounds(t_min: npt.ArrayLike, t_max: npt.ArrayLike, m: int) -> tuple[np.ndarray, np.ndarray]:
    lo = _real_array("t_min", t_min)
    hi = _real_array("t_max", t_max)
    out = []
    for name, b in (("t_min", lo), ("t_max", hi)):
        if b.ndim == 0:
            b = np.full(m, float(b))
        elif b.shape != (m,):
            raise ValueError(f"{name}: expected a scalar or shape ({m},), got shape {b.shape}")
        out.append(np.ascontiguousarray(b))
    return out[0], out[1]


def _check_problem(W: npt.ArrayLike, f: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray, int]:
    Wa = _real_array("W", W)
    fa = _real_array("f", f)
    if Wa.ndim != 2 or Wa.shape[0] != DOF:
        raise ValueError(f"W: expected shape (6, m), got shape {Wa.shape}")
    m = Wa.shape[1]
    if not DOF <= m <= _core.MAX_CABLES:
        raise ValueError(f"W: number of cables m = {m} outside [{DOF}, {_core.MAX_CABLES}]")
    if fa.shape != (DOF,):
        raise ValueError(f"f: expected shape (6,), got shape {fa.shape}")
    return Wa, fa, m


def new_warm_start() -> bytearray:
    """Fresh (cold) warm-start memory for the C core."""
    return bytearray(_core.WARM_START_SIZE)


def _solve(
    W: np.ndarray, f: np.ndarray, lo: np.ndarray, hi: np.ndarray, m: int, code: int, warm: bytearray | None
) -> TDResult:
    tensions = np.zeros(m)
    t_p = np.zeros(m)
    N = np.zeros((m, 2))
    vertices = np.zeros((_core.MAX_VERTICES, 2))
    lines = np.zeros((_core.MAX_VERTICES, 2), dtype=np.int32)
    status, nv, cx, cy, area, margin_l, margin_t, iterations, warm_started, ns = _core.td_solve(
        W, f, lo, hi, m, code, warm, tensions, t_p, N, vertices, lines
    )
    success = TDStatus(status).is_success
    has_polygon = code != _METHODS["closed_form"] and nv > 0
    return TDResult(
        status_code=status,
        tensions=tensions if success else None,
        t_p=t_p,
        N=N,
        vertices=vertices[:nv].copy(),
        vertex_lines=lines[:nv].copy(),
        centroid=np.array([cx, cy]) if (success and has_polygon) else None,
        area=area,
        margin_lambda=margin_l,
        margin_tension=margin_t,
        iterations=iterations,
        warm_started=bool(warm_started),
        compute_ns=ns,
    )


def distribute(
    W: npt.ArrayLike,
    f: npt.ArrayLike,
    t_min: npt.ArrayLike,
    t_max: npt.ArrayLike,
    method: Method = "centroid",
    warm_start: bytearray | None = None,
) -> TDResult:
    """Tension distribution of one problem.

    Args:
        W: wrench matrix (6, m); column i is [u_i ; (R b_i) × u_i].
        f: wrench the cables must apply (6,) [N, N m].
        t_min, t_max: tension bounds [N], scalars or (m,).
        method: "centroid" (default), "enumeration" or "closed_form".
        warm_start: memory from :func:`new_warm_start`, updated on success (None: cold start).
    """
    Wa, fa, m = _check_problem(W, f)
    lo, hi = _bounds(t_min, t_max, m)
    if warm_start is not None and len(warm_start) != _core.WARM_START_SIZE:
        raise ValueError("warm_start: use cspr.tension_distribution.new_warm_start()")
    return _solve(Wa, fa, lo, hi, m, _method_code(method), warm_start)


def distribute_batch(
    W: npt.ArrayLike,
    f: npt.ArrayLike,
    t_min: npt.ArrayLike,
    t_max: npt.ArrayLike,
    method: Method = "centroid",
    warm_start: bool = True,
) -> TDBatchResult:
    """Tension distributions of K problems, in C with the GIL released.

    Args:
        W: (K, 6, m) wrench matrices; f: (K, 6) wrenches; t_min, t_max: scalars or (m,) [N].
        warm_start: carry the polygon vertices from one problem to the next (a trajectory).

    Returns tensions (K, m) (NaN rows where the status is not ok/degenerate), status (K,), compute_ns (K,).
    """
    Wa = _real_array("W", W)
    fa = _real_array("f", f)
    if Wa.ndim != 3 or Wa.shape[1] != DOF:
        raise ValueError(f"W: expected shape (K, 6, m), got shape {Wa.shape}")
    K, _, m = Wa.shape
    if not DOF <= m <= _core.MAX_CABLES:
        raise ValueError(f"W: number of cables m = {m} outside [{DOF}, {_core.MAX_CABLES}]")
    if fa.shape != (K, DOF):
        raise ValueError(f"f: expected shape ({K}, 6), got shape {fa.shape}")
    lo, hi = _bounds(t_min, t_max, m)
    code = _method_code(method)
    T = np.zeros((K, m))
    status = np.zeros(K, dtype=np.int32)
    ns = np.zeros(K, dtype=np.int64)
    _core.td_solve_batch(Wa, fa, lo, hi, m, K, code, new_warm_start() if warm_start else None, T, status, ns)
    T[~((status == TDStatus.OK) | (status == TDStatus.DEGENERATE))] = np.nan
    return TDBatchResult(tensions=T, status=status, compute_ns=ns)


class TensionDistributor:
    """Stateful, warm-started tension distribution for a trajectory (fixed bounds and method).

    >>> td = TensionDistributor(t_min=100.0, t_max=5000.0)
    >>> # for each tick: result = td.solve(W, f)
    """

    def __init__(self, t_min: npt.ArrayLike, t_max: npt.ArrayLike, method: Method = "centroid") -> None:
        self._code = _method_code(method)
        self.method = method
        self._t_min_raw = t_min
        self._t_max_raw = t_max
        self._bounds: tuple[int, np.ndarray, np.ndarray] | None = None
        self._warm = new_warm_start()

    def reset(self) -> None:
        """Forget the previous polygon (the next call starts cold)."""
        self._warm = new_warm_start()

    def solve(self, W: npt.ArrayLike, f: npt.ArrayLike) -> TDResult:
        """Solve one problem, warm-started from the previous successful call."""
        Wa, fa, m = _check_problem(W, f)
        if self._bounds is None or self._bounds[0] != m:
            lo, hi = _bounds(self._t_min_raw, self._t_max_raw, m)
            self._bounds = (m, lo, hi)
        _, lo, hi = self._bounds
        return _solve(Wa, fa, lo, hi, m, self._code, self._warm)
