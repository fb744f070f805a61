"""The population's elementwise passes in C: gradient clip + Adam, bias + ReLU, and the ReLU
backward with the bias gradient, each one pass over the (K, ...) arrays where NumPy makes
several.

Each function does the float32 operations of its NumPy counterpart in
:mod:`swimbench.rl.population` in the same order (compiled without fused multiply-adds; each
vector lane rounds as the scalar code does), so the results are the same numbers
(``tests/test_rl_population.py`` compares the two paths). Compiled once per machine through
:func:`swimbench.kernels.compile_shared_library`; without a C compiler :func:`compiled` has
``None`` entries and the NumPy code runs instead.
"""

from __future__ import annotations

import ctypes
import functools
from types import SimpleNamespace

from swimbench.kernels import compile_shared_library

SOURCE = r"""
#include <math.h>
#define VECTORISED __attribute__((target_clones("avx512f", "avx2", "default")))

/* Gradient-norm clip and Adam for K agents x n parameters (PPOPopulation._clip_and_step):
   g' = s_k g; m += (1 - b1) (g' - m); v = b2 v + ((1 - b2) g') g'; p += (c_k m) / (sqrt(v) / r_k
   + eps). */
VECTORISED
void population_adam(long k_agents, long n, float *restrict p, const float *restrict g,
                     float *restrict m, float *restrict v, const float *scale, const float *root,
                     const float *step, float one_minus_b1, float b2, float one_minus_b2,
                     float eps) {
    for (long k = 0; k < k_agents; k++) {
        float *restrict pk = p + k * n, *restrict mk = m + k * n, *restrict vk = v + k * n;
        const float *restrict gk = g + k * n;
        const float sk = scale[k], rk = root[k], tk = step[k];
        for (long i = 0; i < n; i++) {
            float gi = gk[i] * sk;
            float t = gi - mk[i];
            t = t * one_minus_b1;
            mk[i] = mk[i] + t;
            float u = gi * one_minus_b2;
            u = u * gi;
            vk[i] = vk[i] * b2;
            vk[i] = vk[i] + u;
            float d = sqrtf(vk[i]);
            d = d / rk;
            d = d + eps;
            float w = mk[i] * tk;
            w = w / d;
            pk[i] = pk[i] + w;
        }
    }
}

/* y (K, B, O) += bias (K, O; agent stride bias_stride), then y = max(y, 0) if relu. */
VECTORISED
void population_bias_relu(long k_agents, long rows, long cols, float *restrict y,
                          const float *restrict bias, long bias_stride, int relu) {
    for (long k = 0; k < k_agents; k++) {
        const float *restrict bk = bias + k * bias_stride;
        for (long r = 0; r < rows; r++) {
            float *restrict yr = y + (k * rows + r) * cols;
            for (long c = 0; c < cols; c++) {
                float x = yr[c] + bk[c];
                yr[c] = relu ? (x < 0.0f ? 0.0f : x) : x;
            }
        }
    }
}

/* g (K, B, O) *= (acts > 0) unless acts is NULL; then gb (K, O; agent stride gb_stride) =
   the sum of g over B, row after row. */
VECTORISED
void population_relu_grad_sum(long k_agents, long rows, long cols, float *restrict g,
                              const float *restrict acts, float *restrict gb, long gb_stride) {
    for (long k = 0; k < k_agents; k++) {
        float *restrict gbk = gb + k * gb_stride;
        for (long r = 0; r < rows; r++) {
            float *restrict gr = g + (k * rows + r) * cols;
            if (acts) {
                const float *restrict ar = acts + (k * rows + r) * cols;
                for (long c = 0; c < cols; c++)
                    gr[c] = gr[c] * (ar[c] > 0.0f ? 1.0f : 0.0f);
            }
            if (r == 0)
                for (long c = 0; c < cols; c++) gbk[c] = gr[c];
            else
                for (long c = 0; c < cols; c++) gbk[c] = gbk[c] + gr[c];
        }
    }
}
"""

FLAGS = ("-O3", "-fno-math-errno", "-ffp-contract=off")
_L, _P, _F, _I = ctypes.c_long, ctypes.c_void_p, ctypes.c_float, ctypes.c_int


@functools.cache
def compiled() -> SimpleNamespace:
    """``adam``, ``bias_relu`` and ``relu_grad_sum`` (ctypes functions taking array addresses),
    all ``None`` without a working C compiler."""
    path = compile_shared_library(SOURCE, FLAGS)
    if path is None:
        return SimpleNamespace(adam=None, bias_relu=None, relu_grad_sum=None)
    lib = ctypes.CDLL(str(path))
    signatures = {"adam": [_L, _L] + [_P] * 7 + [_F] * 4,
                  "bias_relu": [_L, _L, _L, _P, _P, _L, _I],
                  "relu_grad_sum": [_L, _L, _L, _P, _P, _P, _L]}
    functions = {}
    for name, argtypes in signatures.items():
        fn = getattr(lib, f"population_{name}")
        fn.argtypes, fn.restype = argtypes, None
        functions[name] = fn
    return SimpleNamespace(**functions)
