"""Fast numeric evaluation: the CasADi expressions of :mod:`swimbench.mechanism`, compiled to C.

The connection, the curvature and the environment's protocol step are built once as CasADi SX functions with
the swimmer parameters as an input, turned into C by CasADi's code generator, wrapped in small
batch loops, compiled with the system C compiler and loaded through ctypes. The numeric path is
therefore the symbolic path, evaluated without an interpreter: there is no second hand-written
model to drift from the first.

The shared library is cached in ``$SWIMBENCH_CACHE`` (default ``~/.cache/swimbench``) under a hash
of its source, so it is compiled once per machine (about a second); concurrent processes write it
to a temporary name and rename it into place. Without a working C compiler the same functions are
evaluated by CasADi's virtual machine instead, with a warning: correct, but about 30x slower.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import math
import os
import shutil
import subprocess
import tempfile
import warnings
from pathlib import Path

import casadi as ca
import numpy as np

from swimbench.mechanism import (N_PARAMS, connection_expr, curvature_expr, joint_pairs,
                                 protocol_step_expr)


def _functions(n_joints: int) -> dict[str, ca.Function]:
    """The kernel functions; every output is row-major so it maps onto a C-contiguous array."""
    alpha = ca.SX.sym("alpha", n_joints)
    params = ca.SX.sym("params", N_PARAMS)
    state = ca.SX.sym("state", 3 + n_joints)
    action = ca.SX.sym("action", n_joints)
    conn = connection_expr(alpha, params)
    limits = ca.SX.sym("limits", 3)  # dt, alpha_max, v_max
    next_state, applied = protocol_step_expr(lambda a: connection_expr(a, params), state, action,
                                             limits[0], limits[1], limits[2])
    # ca.cse merges repeated subexpressions (about 15 % fewer instructions in the step)
    funcs = {
        "connection": ca.Function("sb_connection", [alpha, params], [ca.cse(ca.vec(conn.T))]),
        "step": ca.Function("sb_step", [state, action, limits, params],
                            [ca.cse(ca.vertcat(next_state, applied))]),
    }
    if n_joints >= 2:  # one (3,) block per joint pair, pair by pair
        funcs["curvature"] = ca.Function("sb_curvature", [alpha, params],
                                         [ca.cse(ca.vec(curvature_expr(alpha, params)))])
    return funcs


_DRIVER = """
/* batch drivers: element i reads inputs at stride in_sizes and writes output at stride out_size */
int {name}_batch(const double** inputs, const long long* strides, int n_in, double* out,
                 long long out_size, long long n) {{
  const casadi_real* arg[{sz_arg}];
  casadi_real* res[{sz_res}];
  casadi_int iw[{sz_iw} + 1];
  casadi_real w[{sz_w} + 1];
  for (long long i = 0; i < n; ++i) {{
    for (int k = 0; k < n_in; ++k) arg[k] = inputs[k] + strides[k] * i;
    res[0] = out + out_size * i;
    if ({fname}(arg, res, iw, w, 0)) return 1;
  }}
  return 0;
}}
"""


def _source(funcs: dict[str, ca.Function]) -> str:
    gen = ca.CodeGenerator("swimbench_kernels.c", {"with_header": False})
    for f in funcs.values():
        gen.add(f)
    code = gen.dump()
    for name, f in funcs.items():
        code += _DRIVER.format(name=name, fname=f.name(), sz_arg=f.sz_arg(), sz_res=f.sz_res(),
                               sz_iw=f.sz_iw(), sz_w=f.sz_w())
    return code


def cache_dir() -> Path:
    """Where compiled kernels are cached (``$SWIMBENCH_CACHE``, else ~/.cache/swimbench)."""
    return Path(os.environ.get("SWIMBENCH_CACHE", Path.home() / ".cache" / "swimbench"))



def compile_shared_library(code: str, flags: tuple[str, ...] = (),
                           on_compile=None) -> Path | None:
    """Compile C ``code`` to a shared library in the cache (keyed by a hash of the source and
    ``flags``, extra compiler flags; written to a temporary name and renamed); ``None`` if no
    compiler works. ``on_compile()`` is called first when the library is not cached yet (to
    say that a wait follows). Used for the kernels here, for the optimiser's step derivatives
    (:mod:`swimbench.optim.problem`), MPC and the population's Adam step."""
    key = code if not flags else " ".join((code, *flags))  # flag-free keys as before
    digest = hashlib.sha256(key.encode()).hexdigest()[:16]
    target = cache_dir() / f"kernels-{digest}.so"
    if target.exists():
        return target
    compiler = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if compiler is None:
        return None
    target.parent.mkdir(parents=True, exist_ok=True)
    if on_compile is not None:
        on_compile()
    with tempfile.TemporaryDirectory(dir=target.parent) as tmp:
        src = Path(tmp) / "kernels.c"
        src.write_text(code)
        out = Path(tmp) / "kernels.so"
        proc = subprocess.run([compiler, "-O2", *flags, "-fPIC", "-shared", str(src), "-o",
                               str(out), "-lm"],
                              capture_output=True, text=True)
        if proc.returncode != 0:
            warnings.warn(f"compiling the swimbench kernels failed:\n{proc.stderr[-2000:]}")
            return None
        os.replace(out, target)
    return target


class _Kernel:
    """One compiled (or interpreted) function, called on a batch of inputs."""

    def __init__(self, func: ca.Function, lib, name: str):
        self.func = func
        self.sizes = [func.size1_in(k) for k in range(func.n_in())]
        self.out_size = func.size1_out(0)
        self._batch = None
        if lib is not None:
            self._batch = getattr(lib, f"{name}_batch")
            self._batch.restype = ctypes.c_int
            self._batch.argtypes = [ctypes.POINTER(ctypes.c_void_p), ctypes.c_void_p, ctypes.c_int,
                                    ctypes.c_void_p, ctypes.c_longlong, ctypes.c_longlong]

    def __call__(self, *inputs: np.ndarray, n: int, out: np.ndarray | None = None) -> np.ndarray:
        """Evaluate on ``n`` elements. Each input is a float64 C-contiguous array holding either
        ``n`` rows of its size (batched) or exactly one (broadcast to every element)."""
        if out is None:
            out = np.empty((n, self.out_size))
        self.bind(*inputs, n=n, out=out)()
        return out

    def bind(self, *inputs: np.ndarray, n: int, out: np.ndarray):
        """A zero-argument callable that evaluates on fixed buffers: the fast path for a loop that
        refills ``inputs`` in place (the environments). The buffers must outlive the callable."""
        strides = [0 if x.size == size else size for x, size in zip(inputs, self.sizes)]
        for x, stride in zip(inputs + (out,), strides + [self.out_size]):
            if x.dtype != np.float64 or not x.flags.c_contiguous:
                raise ValueError("kernel buffers must be C-contiguous float64 arrays")
            if stride and x.size < stride * n:
                raise ValueError(f"kernel buffer of {x.size} values is too small for {n} elements")
        if self._batch is None:
            def run():
                args = [x.reshape(-1, size).T if x.size != size else x.reshape(size, 1)
                        for x, size in zip(inputs, self.sizes)]
                out.reshape(n, self.out_size)[...] = np.asarray(self.func.map(n)(*args)).T
            return run
        ptrs = (ctypes.c_void_p * len(inputs))(*[x.ctypes.data for x in inputs])
        stride_arr = np.array(strides, dtype=np.int64)
        batch = self._batch
        args = (ptrs, ctypes.c_void_p(stride_arr.ctypes.data), len(inputs),
                ctypes.c_void_p(out.ctypes.data), self.out_size, n)

        def run():
            if batch(*args):
                raise FloatingPointError("a swimbench kernel reported an evaluation error")
        run.keepalive = (inputs, out, stride_arr, ptrs)
        return run


class Kernels:
    """Compiled connection, curvature and step for swimmers with ``n_joints`` joints."""

    def __init__(self, n_joints: int):
        self.n_joints = n_joints
        funcs = _functions(n_joints)
        path = compile_shared_library(_source(funcs))
        if path is None:
            warnings.warn("no working C compiler: swimbench evaluates its kernels with CasADi's "
                          "virtual machine, which is much slower")
        lib = ctypes.CDLL(str(path)) if path is not None else None
        self.compiled = lib is not None
        self.kernels = {name: _Kernel(f, lib, name) for name, f in funcs.items()}
        self.step_kernel = self.kernels["step"]


@functools.lru_cache(maxsize=None)
def kernels(n_joints: int = 2) -> Kernels:
    """The process-wide kernels for ``n_joints`` joints, compiled or loaded on first use."""
    return Kernels(n_joints)


def _as_shapes(alpha, n_joints: int) -> tuple[np.ndarray, tuple[int, ...]]:
    alpha = np.ascontiguousarray(alpha, dtype=float)
    if alpha.shape[-1:] != (n_joints,):
        raise ValueError(f"alpha must have shape (..., {n_joints}), got {alpha.shape}")
    if not np.all(np.isfinite(alpha)):
        raise ValueError("alpha must be finite")
    return alpha.reshape(-1, n_joints), alpha.shape[:-1]


class SwimmerKernels:
    """Numeric connection and curvature of one swimmer (its parameters bound to the kernels)."""

    def __init__(self, swimmer):
        self.params = np.ascontiguousarray(swimmer.params)
        self.n_joints = swimmer.n_joints
        self.k = kernels(self.n_joints)
        # single-shape fast path: fixed buffers, bound once
        self._alpha = np.zeros(self.n_joints)
        self._single = {}
        for name, kernel in self.k.kernels.items():
            if name != "step":
                out = np.zeros(kernel.out_size)
                self._single[name] = (kernel.bind(self._alpha, self.params, n=1, out=out), out)

    def _eval(self, name: str, alpha, shape: tuple[int, ...]) -> np.ndarray:
        alpha = np.asarray(alpha, dtype=float)
        if alpha.shape == (self.n_joints,):
            if not (math.isfinite(alpha[0]) and math.isfinite(alpha[-1]) and
                    (self.n_joints <= 2 or np.all(np.isfinite(alpha)))):
                raise ValueError("alpha must be finite")
            self._alpha[:] = alpha
            run, out = self._single[name]
            run()
            return out.reshape(shape).copy()
        flat, batch = _as_shapes(alpha, self.n_joints)
        return self.k.kernels[name](flat, self.params, n=len(flat)).reshape(batch + shape)

    def connection(self, alpha) -> np.ndarray:
        return self._eval("connection", alpha, (3, self.n_joints))

    def curvature(self, alpha, pair=None) -> np.ndarray:
        """dA of the 2-D slice ``pair`` = (j, k) of the joints (0-based; ``None``: (0, 1), the
        only one of a three-link swimmer), (..., 3); (k, j) gives -dA^{jk}."""
        if "curvature" not in self.k.kernels:
            raise ValueError("curvature needs at least two joints (three links)")
        pairs = joint_pairs(self.n_joints)
        if pair is None:
            if len(pairs) > 1:
                raise ValueError(f"a swimmer of {self.n_joints} joints has a curvature per 2-D "
                                 f"slice of its shape space: name the joints, pair=(j, k)")
            pair = pairs[0]
        j, k = (int(i) for i in pair)
        if (min(j, k), max(j, k)) not in pairs:
            raise ValueError(f"pair must be two different joints from 0 to {self.n_joints - 1}, "
                             f"got {tuple(pair)!r}")
        values = self._eval("curvature", alpha, (len(pairs), 3))
        column = values[..., pairs.index((min(j, k), max(j, k))), :]
        return column if j < k else -column


def for_swimmer(swimmer) -> SwimmerKernels:
    """Kernels bound to ``swimmer``'s parameters (cached on the swimmer object)."""
    cached = swimmer.__dict__.get("_kernels")
    if cached is None:
        cached = SwimmerKernels(swimmer)
        object.__setattr__(swimmer, "_kernels", cached)
    return cached
