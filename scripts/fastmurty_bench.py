#!/usr/bin/env python3
"""Times fastmurty (dense build) on the 25 best assignments of the Rust bench's 50x50 matrix.

The matrix is Trellis' `bench::dense_uniform(50, 50, 2)` (SplitMix64, uniform [0,1), row-major),
shifted by -51 so that fastmurty's "missed" rows/columns (cost 0) are never worth taking: every
complete assignment then costs exactly 50*51 less, so the ranking is the same problem.

The reference for the k-best assignment's speed (docs/speed.md). fastmurty (Motro & Ghosh) is not
part of Trellis: clone https://github.com/motrom/fastmurty and build its dense library with
gcc -O3 (its Makefile, without -D SPARSE) into mhtda_dense.so. Time it alternately with
`cargo bench -p trellis-bench --bench track -- --murty 1` (the same matrix, the same k).

usage: scripts/fastmurty_bench.py --lib PATH/mhtda_dense.so [--calls 200] [--rounds 1] [--seed 2] [--k 25] [--check]
Prints one line per round: the median per-call time in ms.
"""
import argparse
import time
from ctypes import CDLL, POINTER, Structure, byref, c_bool, c_char_p, c_double, c_int

import numpy as np


class Solution(Structure):
    _fields_ = [("x", POINTER(c_int)), ("y", POINTER(c_int)), ("v", POINTER(c_double))]


class Subproblem(Structure):
    _fields_ = [("buffer", c_char_p), ("m", c_int), ("n", c_int),
                ("rows2use", POINTER(c_int)), ("cols2use", POINTER(c_int)),
                ("eliminateels", POINTER(c_bool)), ("eliminatemiss", c_bool),
                ("solution", Solution)]


class QueueEntry(Structure):
    _fields_ = [("key", c_double), ("val", POINTER(Subproblem))]


class WVssp(Structure):  # dense build
    _fields_ = [("distances", POINTER(c_double)), ("pathback", POINTER(c_int)), ("n", c_int)]


class WVsplit(Structure):  # dense build
    _fields_ = [("row_cost_estimates", POINTER(c_double)), ("row_best_columns", POINTER(c_int)),
                ("m", c_int), ("n", c_int), ("m_start", c_int), ("n_start", c_int)]


class WVda(Structure):  # exactly da.h's WorkvarsforDAStruct
    _fields_ = [("buffer", c_char_p), ("m", c_int), ("n", c_int), ("nsols", c_int),
                ("currentproblem", POINTER(Subproblem)), ("Q", POINTER(QueueEntry)),
                ("sspvars", WVssp), ("splitvars", WVsplit)]


def splitmix_uniform(rows, cols, seed):
    mask = (1 << 64) - 1
    state = seed
    out = np.empty(rows * cols)
    for idx in range(rows * cols):
        state = (state + 0x9E3779B97F4A7C15) & mask
        z = state
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & mask
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & mask
        z ^= z >> 31
        out[idx] = (z >> 11) * (1.0 / (1 << 53))
    return out.reshape(rows, cols)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--lib", required=True, help="fastmurty's dense build (mhtda_dense.so)")
    ap.add_argument("--calls", type=int, default=200)
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--seed", type=int, default=2)
    ap.add_argument("--n", type=int, default=50)
    ap.add_argument("--k", type=int, default=25)
    ap.add_argument("--check", action="store_true", help="print the costs (unshifted)")
    a = ap.parse_args()
    lib = CDLL(a.lib)
    lib.da.argtypes = [POINTER(c_double), c_int, POINTER(c_bool), POINTER(c_double),
                       c_int, POINTER(c_bool), POINTER(c_double),
                       c_int, POINTER(c_int), POINTER(c_double), POINTER(WVda)]
    lib.da.restype = c_int
    lib.allocateWorkvarsforDA.argtypes = [c_int, c_int, c_int]
    lib.allocateWorkvarsforDA.restype = WVda

    n, k = a.n, a.k
    shift = -float(n + 1)
    c = np.ascontiguousarray(splitmix_uniform(n, n, a.seed) + shift)
    wv = lib.allocateWorkvarsforDA(n, n, k)
    out_costs = np.zeros(k)
    out_assocs = np.zeros((k, 2 * n, 2), dtype=np.int32)
    hyp = np.ones((1, n), dtype=np.bool_)
    w = np.zeros(1)
    args = (c.ctypes.data_as(POINTER(c_double)), 1, hyp.ctypes.data_as(POINTER(c_bool)),
            w.ctypes.data_as(POINTER(c_double)), 1, hyp.ctypes.data_as(POINTER(c_bool)),
            w.ctypes.data_as(POINTER(c_double)), k, out_assocs.ctypes.data_as(POINTER(c_int)),
            out_costs.ctypes.data_as(POINTER(c_double)), byref(wv))
    da = lib.da
    assert da(*args) == 0
    if a.check:
        for x in out_costs:
            print(repr(x - n * shift))
        return
    for _ in range(20):
        da(*args)
    for _ in range(a.rounds):
        ts = []
        for _ in range(a.calls):
            t = time.perf_counter()
            da(*args)
            ts.append(time.perf_counter() - t)
        print(f"{1e3 * float(np.median(ts)):.4f}")


main()
