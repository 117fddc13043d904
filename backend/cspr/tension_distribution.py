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
import struct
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
assert METHODS[2] == "closed_form"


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


_LAYOUT: dict[str, int] = _core.TD_RESULT_LAYOUT
_I32 = struct.Struct("=i")
_I64 = struct.Struct("=q")
_F64 = struct.Struct("=d")
_OFF_STATUS, _OFF_M, _OFF_TENSIONS = _LAYOUT["status"], _LAYOUT["m"], _LAYOUT["tensions"]
_CLOSED_FORM = 2  # cspr_td_method's code of "closed_form" (checked against METHODS below)


class TDResult:
    """One tension distribution. Lambda-plane quantities are in the basis ``N`` returned here.

    Read-only (properties). The C core writes its result struct straight into this object's bytes; each field is
    decoded on first access (a call that only needs the tensions does not pay for the polygon). Arrays are writable
    copies, the same object on every access.

    Fields: ``status_code`` (int), ``tensions`` ((m,) [N], None unless ok/degenerate), ``t_p`` ((m,) W⁺ f [N]),
    ``N`` ((m, 2) orthonormal nullspace basis, zeros for closed_form), ``vertices`` ((k, 2) feasible polygon,
    counter-clockwise [N]), ``vertex_lines`` ((k, 2) half-plane ids: 2i = "t_i <= t_max", 2i+1 = "t_i >= t_min"),
    ``centroid`` ((2,) λ_c [N] or None), ``area`` [N²], ``margin_lambda`` (distance of λ_c to the nearest edge line
    [N]), ``margin_tension`` (min over cables of the distance of t to its bounds [N]), ``iterations`` (walk steps or
    crossings tested), ``warm_started`` (first vertex from the previous call's vertices), ``compute_ns`` (the C
    call's wall time [ns]).
    """

    __slots__ = ("_cache", "_code", "_raw")

    def __init__(self, raw: bytes, method_code: int) -> None:
        # the hot path of every call: two slot stores, nothing else (fields are properties without setters)
        self._raw = raw
        self._code = method_code
        self._cache: dict[str, object] | None = None

    def _f64(self, field: str, count: int, shape: tuple[int, ...]) -> np.ndarray:
        arr = np.frombuffer(self._raw, dtype=np.float64, count=count, offset=_LAYOUT[field]).reshape(shape)
        return arr.copy()

    def _cached(self, name: str, build) -> object:  # noqa: ANN001 - a zero-argument callable
        cache = self._cache
        if cache is None:
            cache = self._cache = {}
        try:
            return cache[name]
        except KeyError:
            value = cache[name] = build()
            return value

    @property
    def status_code(self) -> int:
        """The C core's status (cspr_status)."""
        return _I32.unpack_from(self._raw, _LAYOUT["status"])[0]

    @property
    def m(self) -> int:
        """Number of cables."""
        return _I32.unpack_from(self._raw, _LAYOUT["m"])[0]

    @property
    def n_vertices(self) -> int:
        """Number of polygon vertices found (0 if none)."""
        return _I32.unpack_from(self._raw, _LAYOUT["n_vertices"])[0]

    @property
    def tensions(self) -> np.ndarray | None:
        """(m,) tensions [N]; None unless the status is ok or degenerate."""
        raw = self._raw
        if _I32.unpack_from(raw, _OFF_STATUS)[0] not in (0, 1):
            return None
        cache = self._cache
        if cache is not None and "tensions" in cache:
            return cache["tensions"]  # type: ignore[return-value]
        t = np.frombuffer(raw, dtype=np.float64, count=_I32.unpack_from(raw, _OFF_M)[0], offset=_OFF_TENSIONS).copy()
        if cache is None:
            cache = self._cache = {}
        cache["tensions"] = t
        return t

    @property
    def t_p(self) -> np.ndarray:
        """(m,) particular solution W⁺ f [N]."""
        return self._cached("t_p", lambda: self._f64("t_p", self.m, (self.m,)))  # type: ignore[return-value]

    @property
    def N(self) -> np.ndarray:
        """(m, 2) orthonormal nullspace basis (zeros for closed_form)."""
        return self._cached("N", lambda: self._f64("N", 2 * self.m, (self.m, 2)))  # type: ignore[return-value]

    @property
    def vertices(self) -> np.ndarray:
        """(k, 2) feasible polygon, counter-clockwise [N]."""
        nv = self.n_vertices
        return self._cached("vertices", lambda: self._f64("vertices", 2 * nv, (nv, 2)))  # type: ignore[return-value]

    @property
    def vertex_lines(self) -> np.ndarray:
        """(k, 2) half-plane ids crossing at each vertex: 2i = "t_i <= t_max", 2i+1 = "t_i >= t_min"."""
        nv = self.n_vertices

        def build() -> np.ndarray:
            off = _LAYOUT["vertex_lines"]
            return np.frombuffer(self._raw, dtype=np.int32, count=2 * nv, offset=off).reshape(nv, 2).copy()

        return self._cached("vertex_lines", build)  # type: ignore[return-value]

    @property
    def centroid(self) -> np.ndarray | None:
        """(2,) λ_c [N]; None on failure and for closed_form."""
        if not (self.ok and self._code != _CLOSED_FORM and self.n_vertices > 0):
            return None
        return self._cached("centroid", lambda: self._f64("centroid", 2, (2,)))  # type: ignore[return-value]

    @property
    def area(self) -> float:
        """Polygon area in the lambda plane [N²]."""
        return _F64.unpack_from(self._raw, _LAYOUT["area"])[0]

    @property
    def margin_lambda(self) -> float:
        """Distance of λ_c to the nearest polygon edge line [N]."""
        return _F64.unpack_from(self._raw, _LAYOUT["margin_lambda"])[0]

    @property
    def margin_tension(self) -> float:
        """Min over cables of min(t - t_min, t_max - t) [N]."""
        return _F64.unpack_from(self._raw, _LAYOUT["margin_tension"])[0]

    @property
    def iterations(self) -> int:
        """Walk steps (centroid) or crossings tested (enumeration)."""
        return _I32.unpack_from(self._raw, _LAYOUT["iterations"])[0]

    @property
    def warm_started(self) -> bool:
        """True when the first vertex came from the previous call's vertices."""
        return bool(_I32.unpack_from(self._raw, _LAYOUT["warm_started"])[0])

    @property
    def compute_ns(self) -> int:
        """Wall time of the C call [ns] (timed by the binding)."""
        return _I64.unpack_from(self._raw, _LAYOUT["compute_ns"])[0]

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
        return self.status_code in (0, 1)  # TDStatus.OK, TDStatus.DEGENERATE (a plain int test: hot path)

    def raise_for_status(self) -> TDResult:
        """Return self if ok, else raise :class:`CoreError`."""
        if not self.ok:
            raise CoreError(self.status_code, "tension distribution")
        return self

    def __repr__(self) -> str:
        return (
            f"TDResult(status={self.status!r}, method={METHODS[self._code]!r}, tensions={self.tensions!r}, "
            f"n_vertices={self.n_vertices}, area={self.area!r}, compute_ns={self.compute_ns})"
        )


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
    return np.asarray(arr, dtype=np.float64, order="C")  # (ascontiguousarray would turn 0-d into 1-d); no copy if ready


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
    W: np.ndarray, f: np.ndarray, lo: np.ndarray, hi: np.ndarray, code: int, warm: bytearray | memoryview | None
) -> TDResult:
    """The C call on validated, converted inputs. A warm start that is not a bytearray (any writable buffer of the
    right size is accepted) goes through a bytearray copy."""
    if warm is None or type(warm) is bytearray:
        raw = _core.td_solve_fast(W, f, lo, hi, code, warm)
    else:
        tmp = bytearray(warm)
        raw = _core.td_solve_fast(W, f, lo, hi, code, tmp)
        memoryview(warm).cast("B")[:] = tmp
    if raw is None:  # cannot happen on converted inputs; a bug if it does
        raise RuntimeError("tension distribution: the core refused converted inputs")
    return TDResult(raw, code)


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

    Fast path (about 1-2 µs): W and f C-contiguous float64 arrays of shapes (6, m) and (6,), bounds Python floats or
    ints or (m,) float64 arrays, warm_start None or a bytearray; the binding checks these in C. Anything else is
    validated and converted here first, with the errors below.
    """
    if type(method) is str:
        code = _METHODS.get(method)
        if code is not None:
            raw = _core.td_solve_fast(W, f, t_min, t_max, code, warm_start)
            if raw is not None:
                return TDResult(raw, code)
    Wa, fa, m = _check_problem(W, f)
    lo, hi = _bounds(t_min, t_max, m)
    if warm_start is not None and len(warm_start) != _core.WARM_START_SIZE:
        raise ValueError("warm_start: use cspr.tension_distribution.new_warm_start()")
    return _solve(Wa, fa, lo, hi, _method_code(method), warm_start)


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

    Bounds are converted once (per number of cables); on ready float64 arrays a call costs about 1 µs of Python.
    """

    def __init__(self, t_min: npt.ArrayLike, t_max: npt.ArrayLike, method: Method = "centroid") -> None:
        self._code = _method_code(method)
        self.method = method
        self._t_min_raw = t_min
        self._t_max_raw = t_max
        # bounds as the fast path takes them: exact Python scalars as they are, others once converted for m cables
        scalar = (float, int)
        self._lo: object = t_min if type(t_min) in scalar else None
        self._hi: object = t_max if type(t_max) in scalar else None
        self._warm = new_warm_start()

    def reset(self) -> None:
        """Forget the previous polygon (the next call starts cold)."""
        self._warm = new_warm_start()

    def solve(self, W: npt.ArrayLike, f: npt.ArrayLike) -> TDResult:
        """Solve one problem, warm-started from the previous successful call."""
        if self._lo is not None and self._hi is not None:
            raw = _core.td_solve_fast(W, f, self._lo, self._hi, self._code, self._warm)
            if raw is not None:
                return TDResult(raw, self._code)
        Wa, fa, m = _check_problem(W, f)
        lo, hi = _bounds(self._t_min_raw, self._t_max_raw, m)
        if type(self._t_min_raw) not in (float, int) or type(self._t_max_raw) not in (float, int):
            self._lo, self._hi = lo, hi
        return _solve(Wa, fa, lo, hi, self._code, self._warm)
