r"""DAQP's C API through ctypes: the same solver as ``daqp``, callable from numba code.

The ``daqp`` Python package (a Cython wrapper) is one shared library that also exports
DAQP's C functions. This module loads that library (found from ``daqp.__file__``) with
:mod:`ctypes` and declares the functions the package's own wrapper calls:

* ``daqp_quadprog(res, qp, settings)``: one cold solve, what ``daqp.solve`` runs;
* ``setup_daqp_main`` / ``daqp_update_ldp`` / ``daqp_solve``: a persistent workspace,
  what ``daqp.Model.setup`` / ``.update`` / ``.solve`` run (the working set of the last
  solve is the next solve's warm start).

Every pointer argument is declared as a 64-bit integer (an array's
``arr.ctypes.data``), so the same function objects work from Python and from
``numba.njit`` code (numba calls ctypes function pointers in nopython mode). The
solver is DAQP's own; nothing here solves a QP.

Struct layouts (daqp 0.11.0, x86-64), checked against the installed binary: the
package's wrapper fills a 64-byte ``DAQPResult`` (``x``, ``lam``, ``fval``,
``soft_slack``, ``exitflag``, ``iter``, ``nodes``, ``solve_time``, ``setup_time``) and an
80-byte ``DAQPProblem`` (``n``, ``m``, ``ms``, then the pointers ``H``, ``f``, ``A``,
``bupper``, ``blower``, ``sense``, ``break_points``, then ``nh``, ``problem_type``); the
settings are written by ``daqp_default_settings`` itself (136 bytes in 0.11, so this
module reserves :data:`SETTINGS_BYTES`), and the workspace is opaque (DAQP allocates its
members; this module reserves :data:`WORKSPACE_BYTES` zeroed bytes, 0.11's is 328).
:func:`check_layout` verifies the layout against ``daqp.solve`` at import time on one
small QP and raises :class:`~aiauv_gym.errors.ConfigurationError` for a build whose
answer differs.

Data conventions (DAQP's): minimise :math:`\tfrac12 x^\top H x + f^\top x` subject to
:math:`b_l \le [x_{1..m_s};\ A x] \le b_u`, ``H`` and ``A`` row-major, ``|b| <= 1e30``.
"""

from __future__ import annotations

import ctypes
import math
from typing import Any

import daqp
import numpy as np
from numba import njit

from aiauv_gym.errors import ConfigurationError, InputShapeError

#: DAQP's C structs this module builds or reserves memory for, and the fields of the two
#: it fills itself, in their order in memory (daqp 0.11.0, x86-64; see the docstring).
C_STRUCTS = ("DAQPProblem", "DAQPResult", "DAQPSettings", "DAQPWorkspace")
PROBLEM_FIELDS = (
    "n", "m", "ms", "H", "f", "A", "bupper", "blower", "sense", "break_points", "nh",
    "problem_type",
)  # fmt: skip
RESULT_FIELDS = (
    "x", "lam", "fval", "soft_slack", "exitflag", "iter", "nodes", "solve_time", "setup_time",
)  # fmt: skip

SETTINGS_BYTES = 512
"""Bytes reserved for a ``DAQPSettings`` (0.11 writes 136)."""
WORKSPACE_BYTES = 4096
"""Bytes reserved, zeroed, for a ``DAQPWorkspace`` (0.11's is 328)."""
RESULT_DOUBLES = 8
"""A ``DAQPResult`` as float64 words: x, lam, fval, soft_slack, (exitflag, iter),
(nodes, pad), solve_time, setup_time."""
PROBLEM_WORDS = 10
"""A ``DAQPProblem`` as int64 words (80 bytes)."""
UPDATE_ALL = 1 | 2 | 4 | 8
"""``daqp_update_ldp`` mask of ``Model.update(H=, f=, A=, bupper=, blower=)``:
``DAQP_UPDATE_Rinv | _M | _v | _d``."""
EXIT_OPTIMAL = 1
DAQP_INF = 1e30

# the kernels call ctypes function pointers, whose addresses differ per process: numba
# cannot cache them, so they compile at first use (about a second)
_JIT = {"cache": False, "nogil": True}

_SYMBOLS = (
    "daqp_quadprog",
    "daqp_default_settings",
    "setup_daqp_main",
    "daqp_update_ldp",
    "daqp_solve",
    "free_daqp_workspace",
    "free_daqp_ldp",
)


def _load() -> ctypes.CDLL:
    """The ``daqp`` package's shared library, with its C symbols declared."""
    path = getattr(daqp, "__file__", None)
    if not path:
        raise ConfigurationError("cannot locate the daqp shared library: daqp has no __file__")
    try:
        lib = ctypes.CDLL(path)
    except OSError as err:  # pragma: no cover - platform specific
        raise ConfigurationError(f"cannot load the daqp shared library {path}: {err}") from err
    missing = [s for s in _SYMBOLS if not hasattr(lib, s)]
    if missing:
        raise ConfigurationError(
            f"the daqp library {path} does not export {missing} (a build without DAQP's C "
            "API symbols); the compiled DAQP path needs the daqp wheel from PyPI (0.11)"
        )
    p, i = ctypes.c_int64, ctypes.c_int
    signatures = {
        "daqp_quadprog": ([p, p, p], None),
        "daqp_default_settings": ([p], None),
        "setup_daqp_main": ([p, p, p, i], i),
        "daqp_update_ldp": ([i, p, p], i),
        "daqp_solve": ([p, p], None),
        "free_daqp_workspace": ([p], None),
        "free_daqp_ldp": ([p], None),
    }
    for name, (args, res) in signatures.items():
        fn = getattr(lib, name)
        fn.argtypes, fn.restype = args, res
    return lib


_LIB = _load()
_quadprog = _LIB.daqp_quadprog
_default_settings = _LIB.daqp_default_settings
_setup_main = _LIB.setup_daqp_main
_update_ldp = _LIB.daqp_update_ldp
_solve_work = _LIB.daqp_solve
_free_workspace = _LIB.free_daqp_workspace
_free_ldp = _LIB.free_daqp_ldp


def default_settings() -> np.ndarray:
    """DAQP's default settings, as written by ``daqp_default_settings`` (a byte buffer)."""
    buf = np.zeros(SETTINGS_BYTES, dtype=np.uint8)
    _default_settings(buf.ctypes.data)
    return buf


def _problem_struct(
    n: int, m: int, ms: int, H: np.ndarray, f: np.ndarray, A: np.ndarray, bu, bl, sense
) -> np.ndarray:
    """A ``DAQPProblem`` (int64 words) pointing into the given arrays (kept by the caller)."""
    words = np.zeros(PROBLEM_WORDS, dtype=np.int64)
    ints = words.view(np.int32)
    ints[0], ints[1], ints[2] = n, m, ms
    words[2] = H.ctypes.data
    words[3] = f.ctypes.data
    words[4] = A.ctypes.data if A.size else 0
    words[5] = bu.ctypes.data if m else 0
    words[6] = bl.ctypes.data if m else 0
    words[7] = sense.ctypes.data if m else 0
    return words  # break_points NULL, nh 0, problem_type 0 (a QP)


@njit(**_JIT)
def _quadprog_kernel(res, x, lam, problem, settings):  # pragma: no cover - compiled
    """Point the result at x and lam, call ``daqp_quadprog``; return (exitflag, iter)."""
    ri = res.view(np.int64)
    ri[0] = x.ctypes.data
    ri[1] = lam.ctypes.data
    for k in range(2, res.shape[0]):
        ri[k] = 0
    _quadprog(res.ctypes.data, problem.ctypes.data, settings.ctypes.data)
    flags = res.view(np.int32)
    return flags[8], flags[9]


def quadprog(
    H: np.ndarray,
    f: np.ndarray,
    A: np.ndarray,
    bupper: np.ndarray,
    blower: np.ndarray,
    settings: np.ndarray | None = None,
) -> tuple[np.ndarray, float, int, dict[str, Any]]:
    """One cold DAQP solve through the C API: the answer of ``daqp.solve`` bit for bit.

    Args:
        H: Cost matrix. Shape (n, n).
        f: Linear cost. Shape (n,).
        A: Constraint rows. Shape (mA, n).
        bupper: Upper bounds, the ``m - mA`` simple bounds first. Shape (m,).
        blower: Lower bounds. Shape (m,).
        settings: A buffer from :func:`default_settings` (default: DAQP's defaults).

    Returns:
        ``(x, fval, exitflag, info)`` like ``daqp.solve`` (``info``: ``iterations``,
        ``lam``).
    """
    H = np.ascontiguousarray(H, dtype=np.float64)
    f = np.ascontiguousarray(f, dtype=np.float64)
    A = np.ascontiguousarray(A, dtype=np.float64)
    bu = np.ascontiguousarray(bupper, dtype=np.float64)
    bl = np.ascontiguousarray(blower, dtype=np.float64)
    n, m = f.shape[0], bu.shape[0]
    if H.shape != (n, n) or A.ndim != 2 or A.shape[1] != n or bl.shape != (m,):
        raise InputShapeError(
            f"quadprog: H {H.shape}, f {f.shape}, A {A.shape}, bounds {bu.shape}/{bl.shape}"
        )
    sense = np.zeros(m, dtype=np.int32)
    x, lam = np.empty(n), np.empty(m)
    problem = _problem_struct(n, m, m - A.shape[0], H, f, A, bu, bl, sense)
    res = np.zeros(RESULT_DOUBLES)
    settings = default_settings() if settings is None else settings
    flag, iters = _quadprog_kernel(res, x, lam, problem, settings)
    return x, float(res[2]), int(flag), {"iterations": int(iters), "lam": lam}


@njit(**_JIT)
def workspace_solve(
    k, ready, work, problem, res, x, lam, mask=UPDATE_ALL
):  # pragma: no cover - compiled
    """Solve slot ``k`` of a :class:`Workspaces` after its data arrays were written.

    What ``daqp.Model`` does for ``DenseQP``'s DAQP backend: the first call (or the first
    after :func:`workspace_forget`) sets the workspace up (``setup_daqp_main``), later
    calls update it (``daqp_update_ldp(mask)``) and keep the working set as the warm
    start; then ``daqp_solve``. Usable in ``prange`` (each slot its own workspace).

    Returns:
        ``(exitflag, iterations)``; a failed setup gives its negative flag and 0.
    """
    w = work[k].ctypes.data
    p = problem[k].ctypes.data
    if ready[k] == 1:
        _update_ldp(mask, w, p)
    else:
        if ready[k] == 2:  # set up before: free it first (as Model.setup does)
            _free_workspace(w)
            _free_ldp(w)
        flag = _setup_main(p, w, 0, 0)
        if flag < 0:
            ready[k] = 0  # setup_daqp_main freed what it allocated
            return flag, 0
        ready[k] = 1
    r = res[k]
    ri = r.view(np.int64)
    ri[0] = x[k].ctypes.data
    ri[1] = lam[k].ctypes.data if lam.shape[1] else 0
    for j in range(2, r.shape[0]):
        ri[j] = 0
    _solve_work(r.ctypes.data, w)
    flags = r.view(np.int32)
    return flags[8], flags[9]


@njit(**_JIT)
def slot_quadprog(k, problem, res, x, lam, settings):  # pragma: no cover - compiled
    """A cold ``daqp_quadprog`` of slot ``k``'s data (``daqp.solve``'s answer); no state.

    Usable in ``prange``. Returns ``(exitflag, iterations)``.
    """
    r = res[k]
    ri = r.view(np.int64)
    ri[0] = x[k].ctypes.data
    ri[1] = lam[k].ctypes.data if lam.shape[1] else 0
    for j in range(2, r.shape[0]):
        ri[j] = 0
    _quadprog(r.ctypes.data, problem[k].ctypes.data, settings.ctypes.data)
    flags = r.view(np.int32)
    return flags[8], flags[9]


@njit(**_JIT)
def workspace_forget(k, ready):  # pragma: no cover - compiled
    """Make slot ``k``'s next solve a cold setup (``DenseQP`` after a failed answer)."""
    if ready[k] == 1:
        ready[k] = 2


class Workspaces:
    """``count`` persistent DAQP workspaces for QPs of one size (one per vehicle, say).

    Slot ``k``'s data are the arrays ``H[k]`` (n, n), ``f[k]`` (n,), ``A[k]`` (mA, n),
    ``bupper[k]``, ``blower[k]`` (m,) (``m = n_bounds + mA``, the simple bounds first);
    write them, then call :func:`workspace_solve` (compiled, from Python or numba code)
    with ``(k, self.ready, self.work, self.problem, self.result, self.x, self.lam)``:
    the answer is in ``x[k]``, ``lam[k]``. The same sequence of solves gives the same
    answers as one ``daqp.Model`` per slot set up once and then updated.

    Args:
        count: Number of slots.
        n: Variables.
        n_ineq: General rows mA.
        n_bounds: Simple bounds ms (the first ms variables), default n.
    """

    def __init__(self, count: int, n: int, n_ineq: int, n_bounds: int | None = None) -> None:
        ms = n if n_bounds is None else int(n_bounds)
        if count < 1 or n < 1 or n_ineq < 0 or not 0 <= ms <= n:
            raise ConfigurationError(
                f"Workspaces needs count, n >= 1, n_ineq >= 0, 0 <= n_bounds <= n; got "
                f"{count}, {n}, {n_ineq}, {ms}"
            )
        m = ms + n_ineq
        self.count, self.n, self.n_ineq, self.m = int(count), int(n), int(n_ineq), m
        self.H = np.zeros((count, n, n))
        self.f = np.zeros((count, n))
        self.A = np.zeros((count, n_ineq, n))
        self.bupper = np.zeros((count, m))
        self.blower = np.zeros((count, m))
        self.sense = np.zeros((count, m), dtype=np.int32)
        self.x = np.zeros((count, n))
        self.lam = np.zeros((count, m))
        self.result = np.zeros((count, RESULT_DOUBLES))
        self.work = np.zeros((count, WORKSPACE_BYTES), dtype=np.uint8)
        self.ready = np.zeros(count, dtype=np.int64)
        self._work_pointers = [int(self.work[k].ctypes.data) for k in range(count)]
        self.problem = np.stack(
            [
                _problem_struct(
                    n, m, ms, self.H[k], self.f[k], self.A[k], self.bupper[k],
                    self.blower[k], self.sense[k],
                )
                for k in range(count)
            ]
        )  # fmt: skip

    def __del__(self) -> None:
        ready, pointers = getattr(self, "ready", None), getattr(self, "_work_pointers", None)
        if ready is None or pointers is None:
            return
        # plain Python and the pointers taken at construction: at interpreter exit
        # numpy's lazy imports (``arr.ctypes``) are gone
        for k, w in enumerate(pointers):
            if ready[k]:
                _free_workspace(w)
                _free_ldp(w)
                ready[k] = 0

    def __getstate__(self) -> dict:
        raise TypeError("DAQP workspaces hold C memory and cannot be pickled")


def check_layout() -> None:
    """Solve one small QP through :func:`quadprog` and ``daqp.solve``; raise if they differ.

    Raises:
        ConfigurationError: If the answers are not bit for bit the same (a daqp build
            whose structs differ from the layout this module assumes).
    """
    H = np.array([[2.0, 0.5, 0.0], [0.5, 1.0, 0.1], [0.0, 0.1, 3.0]])
    f = np.array([1.0, -2.0, 0.5])
    A = np.array([[1.0, 1.0, 1.0], [1.0, -1.0, 0.0]])
    bu = np.array([0.4, 1.0, 1.0, 0.5, 0.2])
    bl = np.array([-1.0, -1.0, -1.0, -DAQP_INF, -0.3])
    x_ref, f_ref, flag_ref, _ = daqp.solve(H, f, A, bu, bl)
    x, fval, flag, _ = quadprog(H, f, A, bu, bl)
    same = flag == flag_ref and x.tobytes() == np.asarray(x_ref).tobytes()
    if not same or not math.isclose(fval, f_ref, rel_tol=0.0, abs_tol=0.0):
        raise ConfigurationError(
            f"the daqp C API in {daqp.__file__} does not match this module's struct layout "
            f"(flag {flag} vs {flag_ref}, x {x} vs {x_ref}); use the Python daqp path"
        )


__all__ = [
    "DAQP_INF",
    "EXIT_OPTIMAL",
    "UPDATE_ALL",
    "Workspaces",
    "check_layout",
    "default_settings",
    "quadprog",
    "slot_quadprog",
    "workspace_forget",
    "workspace_solve",
]
