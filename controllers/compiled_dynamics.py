"""F_δ and its stage Jacobians as CasADi functions, compiled to C at first use where possible.

The Gauss–Newton iteration (:mod:`controllers.gauss_newton`) evaluates, along every chain, the
discrete dynamics x_{h+1} = F_δ(x_h, u_h) (the simulator's 4 RK4 substeps) with A_h = ∂F/∂x and
B_h = ∂F/∂u. These are small functions of one model (a few thousand operations), the same for
every coupling pattern, so they are generated as C and compiled once per process and model, in
a private temporary directory, with the system C compiler (CasADi's ``shell`` compiler: ~1 s).
A compiler is never required: without one, or if compiling fails, the interpreted functions are
used (about 3–5× slower) and a warning says so once. Set ``DRHC_ENV_NO_COMPILE=1`` to skip
compiling. :class:`BufferedRollout` calls the (interpreted) plan rollout of
:class:`~controllers.nlp.NonlinearProblem` the same way, through NumPy buffers.
"""

from __future__ import annotations

import hashlib
import os
import pickle
import shutil
import tempfile
import warnings
from typing import Any

import numpy as np

from drhc_env.models import VehicleModel

COMPILE_FLAGS = ["-O2"]
_CACHE: dict[tuple[Any, ...], tuple[Any, bool]] = {}
_WARNED = False
_TMPDIR: str | None = None


def _model_key(model: VehicleModel, dt: float) -> tuple[Any, ...]:
    """The model's parameters (as the problem cache keys them) and δ."""
    digest = hashlib.blake2b(pickle.dumps(model, protocol=5), digest_size=20).digest()
    return (digest, float(dt))


def _compiler_available() -> bool:
    if os.environ.get("DRHC_ENV_NO_COMPILE", "") not in ("", "0"):
        return False
    return shutil.which(os.environ.get("CC", "gcc")) is not None


def _warn_once(reason: str) -> None:
    global _WARNED
    if not _WARNED:
        _WARNED = True
        warnings.warn(
            f"drhc-env: {reason}; the nonlinear controllers use CasADi's interpreted functions"
            " (correct, about 3-5x slower per solve)",
            RuntimeWarning,
            stacklevel=3,
        )


def stage_function(model: VehicleModel, dt: float, width: int) -> tuple[Any, bool]:
    """One stage with its input sensitivities, and whether it is compiled.

    (x, G, u) ↦ (F_δ(x, u), [B | A G[:, :width − m]]) with A = ∂F/∂x, B = ∂F/∂u: carried along a
    chain (:class:`ChainEvaluator`), G after stage h holds ∂x_{h+1}/∂u_k for k = h, h − 1, … in
    blocks of m columns (the newest input first). Built once per process, model and width;
    compiled when a C compiler is available.
    """
    key = (*_model_key(model, dt), int(width))
    hit = _CACHE.get(key)
    if hit is not None:
        return hit
    import casadi as ca

    from controllers.shooting import discrete_dynamics

    n, m = model.n, model.m
    step = discrete_dynamics(model, dt)
    x = ca.SX.sym("x", n)
    g = ca.SX.sym("G", n, width)
    u = ca.SX.sym("u", m)
    xn = step(x, u)
    a, b = ca.jacobian(xn, x), ca.jacobian(xn, u)
    outputs = [xn, ca.densify(ca.horzcat(b, ca.mtimes(a, g[:, : width - m])))]
    fun: Any = None
    compiled = False
    if _compiler_available():
        global _TMPDIR
        try:
            if _TMPDIR is None:
                _TMPDIR = tempfile.mkdtemp(prefix="drhc-env-jit-")
            opts: dict[str, Any] = {
                "jit": True,
                "compiler": "shell",
                "jit_options": {"flags": COMPILE_FLAGS, "verbose": False, "directory": _TMPDIR},
                "jit_temp_suffix": True,
            }
            fun = ca.Function("stage", [x, g, u], outputs, opts)
            fun(ca.DM.zeros(n), ca.DM.zeros(n, width), ca.DM.zeros(m))  # compiled now, or raises
            compiled = True
        except Exception as e:  # any compiler failure: interpreted instead
            fun = None
            _warn_once(f"compiling the dynamics failed ({type(e).__name__}: {e})")
    else:
        _warn_once("no C compiler found (or DRHC_ENV_NO_COMPILE is set)")
    if fun is None:
        fun = ca.Function("stage", [x, g, u], outputs)
    _CACHE[key] = (fun, compiled)
    return fun, compiled


class ChainEvaluator:
    """One chain of L stages: (x_0, U) ↦ (x_1 … x_L, ∂(x_1 … x_L)/∂U) through CasADi's buffers.

    The call goes through :meth:`casadi.Function.buffer` on NumPy arrays bound once (no
    conversion to and from ``DM``: ~10× cheaper than a call for these sizes). The outputs are
    this evaluator's arrays, overwritten by the next call.

    Args:
        model: The vehicle model.
        dt: δ in s.
        length: L, the chain's stages.
        width: Sensitivity columns of :func:`stage_function` (≥ L m: the longest chain's inputs).
    """

    def __init__(self, model: VehicleModel, dt: float, length: int, width: int) -> None:
        n, m = model.n, model.m
        if width < length * m:
            raise ValueError(f"width {width} < L m = {length * m}")
        stage, self.compiled = stage_function(model, dt, width)
        self._fun = stage.mapaccum(f"chain{length}", length, 2)
        self.start = np.zeros(n)
        self._g0 = np.zeros(n * width)
        self.inputs = np.zeros(length * m)  # u_0, u_1, … (z's order)
        self.states = np.zeros(length * n)  # x_1, …, x_L
        self._g = np.zeros(n * width * length + 1)  # G after each stage, and one 0 at the end
        # ∂x_{h+1}/∂u_k (row h n + i, column k m + j) = G_h[i, (h − k) m + j] for k ≤ h, else 0;
        # G_h[i, c] sits at (h width + c) n + i (column-major n × width L)
        h, i, k, j = np.ix_(range(length), range(n), range(length), range(m))
        index = ((h * width + (h - k) * m + j) * n + i) + 0 * k
        self._sens_index = np.where(k <= h, index, len(self._g) - 1).reshape(length * n, length * m)
        self._buffer, self._evaluate = self._fun.buffer()
        for pos, arr in enumerate((self.start, self._g0, self.inputs)):
            self._buffer.set_arg(pos, memoryview(arr))  # type: ignore[arg-type]
        self._buffer.set_res(0, memoryview(self.states))  # type: ignore[arg-type]
        self._buffer.set_res(1, memoryview(self._g[:-1]))  # type: ignore[arg-type]

    def __call__(self, start: np.ndarray, inputs: np.ndarray) -> None:
        """Evaluate at (x_0, U); read :attr:`states` and :meth:`sensitivity`."""
        self.start[:] = start
        self.inputs[:] = inputs
        self._evaluate()

    def sensitivity(self) -> np.ndarray:
        """∂(x_1 … x_L)/∂(u_0 … u_{L−1}) of the last evaluation, (L n × L m)."""
        out: np.ndarray = self._g.take(self._sens_index)
        return out


class BufferedRollout:
    """x_0, U ↦ (x_0 … x_L) through one CasADi rollout (``mapaccum`` of F_δ) and NumPy buffers.

    Args:
        fun: The rollout (x_0 (n), U (m × L)) ↦ (x_1 … x_L) (n × L).
        n, m, length: State and input sizes, L.
    """

    def __init__(self, fun: Any, n: int, m: int, length: int) -> None:
        self._start = np.zeros(n)
        self._inputs = np.zeros(length * m)  # U (m × L) column-major: u_0, u_1, … in turn
        self._states = np.zeros((length + 1) * n)
        self._fun = fun  # kept alive: the buffer refers to it
        self._buffer, self._evaluate = fun.buffer()
        self._buffer.set_arg(0, memoryview(self._start))  # type: ignore[arg-type]
        self._buffer.set_arg(1, memoryview(self._inputs))  # type: ignore[arg-type]
        self._buffer.set_res(0, memoryview(self._states[n:]))  # type: ignore[arg-type]
        self._shape = (length + 1, n)

    def __call__(self, x0: np.ndarray, u: np.ndarray) -> np.ndarray:
        """States (L + 1, n), a new array."""
        self._start[:] = x0
        self._inputs[:] = u.ravel()
        self._evaluate()
        out = self._states.reshape(self._shape).copy()
        out[0] = x0
        return out
