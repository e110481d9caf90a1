"""Coupled frame-crane integration: load cases I and III (thesis Sec. 4.5).

The frame ``M q'' + C q' + K q = P_e f_s + F_ext`` is advanced by Newmark-beta, the crane
(trolley position, swing angles, cable stretch) by RK4 of the CasADi-derived equations
(:mod:`gantryctl.eom`). They meet through the support coordinates ``s = P_e^T q``, the
DOFs of the top-beam element under the trolley, and the generalized force ``f_s`` the
crane puts on them.

Three couplings (DESIGN.md, physics decision 3):

``"thesis"``
    The staggered scheme of Sec. 4.5: RK4 advances the crane with the frame motion of
    the last step (its acceleration held over the step), then Newmark advances the frame
    with the new reaction forces and the moving-mass matrices at the new trolley
    position. First order in the coupling; slowly unstable for the undamped thesis
    crane at dt = 0.005 s (see docs/coupled.md).
``"corrected"`` (default)
    The stagger done twice per step: the second pass gives the crane exactly the frame
    motion Newmark assumes (constant average acceleration over the step) and
    re-evaluates the force. Second order; agrees with the converged iteration.
``"iterated"``
    The stagger repeated to a fixed point within each step (reference).

The moving mass ``(m_T + m_p)`` is kept implicit in Newmark (its Coriolis and
centrifugal matrices too, Eq. 12-16) so the stagger stays stable for a heavy payload on
a light frame (no added-mass instability); the rest of the crane force is explicit.
The constant effective matrix is factored once and the moving element enters by a
rank-3 Woodbury update (physics decision 4).

Axes and units: x along the top beam, y up, z lateral; SI.
"""

from __future__ import annotations

import ctypes
import math
import os
import threading
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .eom import CraneParams, build_crane_model, direct_field, element_field, point_field
from . import compiled as _compiled
from .compiled import native_vector
from .integrate import RK4_STAGE_SAMPLE, rk_step, tableau
from .errors import GantryError, SimulationError, check_positive
from .fe.assemble import FEModel, element_rotations, static_solve
from .fe.element import shape_functions
from .newmark import (DENSE_MAX, KERNEL_FLAGS, NEWMARK_C, BandedCholesky, MovingNewmark, _isa_flags, _type_newmark,
                      native_library)

__all__ = [
    "BandedCholesky",
    "NativeRoll",
    "NativeMap",
    "shared",
    "TopBeamSupport",
    "DirectSupport",
    "MovingNewmark",
    "CoupledSimulator",
    "rk4_dt_limit",
    "stage_inputs",
    "crossing_time",
    "first_root",
]

#: Coupling schemes: passes of the crane-frame stagger per step.
COUPLINGS = ("thesis", "corrected", "iterated")

#: Compiled coupling passes, per crane model and moving mass (one process).
_PASS_CACHE = {}

#: Keep ``Z_e = A0^{-1} P_e`` for every support element while they fit in this many bytes
#: (then ``q1 = y0 + Z_e c_e`` costs 12 n flops); beyond, the moving element's share is one
#: more banded solve a step and ``G_e`` comes from the selected inverse (memory O(n)).
Z_MAX_BYTES = 32 * 2**20

#: Steps per call of the native loop in :meth:`CoupledSimulator.run`.
NATIVE_CHUNK = 1000


#: Compiler flags of the compiled coupling passes (CasADi C; -O1 compiles these long
#: straight-line functions in a fraction of -O2's time for the same speed).
PASS_FLAGS = ("-O1", *_isa_flags(), "-ffp-contract=off")
#: Flags of the rolled steps (:class:`NativeRoll`): -O3 runs the reduced plant's DOP853
#: step 1.5x faster than -O1 (-O2: 1.4x) for ~25 % more compile time (measured on the
#: 20-mode plant, 3.6 s against 3.3 s at -O2), with the same numbers (no contraction).
ROLL_FLAGS = ("-O3", *_isa_flags(), "-ffp-contract=off")

#: The modules whose code builds a coupling pass's expression graph (besides the support
#: field's own module): their bytes are part of the pass's cache key (see
#: :func:`pass_sources`; ``tests/test_recipes.py`` checks that no other gantryctl code runs
#: while a pass is built).
PASS_MODULES = ("gantryctl.coupled", "gantryctl.eom", "gantryctl.integrate", "gantryctl.compiled")


def pass_sources(cm):
    """Source files that decide the coupling passes of the crane model ``cm``.

    :data:`PASS_MODULES` and the module defining the support field's function.

    Parameters
    ----------
    cm : CraneModel

    Returns
    -------
    tuple of str or None
        None when one of them has no readable source file (then no recipe is used).
    """
    import sys

    mods = list(PASS_MODULES)
    fmod = getattr(cm.field.func, "__module__", None)
    if fmod and fmod not in mods:
        mods.append(fmod)
    files = {getattr(sys.modules.get(m), "__file__", None) for m in mods}
    if None in files or not all(os.path.isfile(f) for f in files):
        return None  # a source that cannot be read cannot key a recipe
    return tuple(sorted(files))


def _native_pass(fun, enabled):
    """A :class:`~gantryctl.compiled.NativeVectorFunction` of ``fun`` built with :data:`PASS_FLAGS`."""
    if not enabled or _compiled._compiler() is None:
        return native_vector(fun, enabled=False)
    return _compiled.NativeVectorFunction(_compiled.library(fun, PASS_FLAGS), fun, PASS_FLAGS)


def _packed_inputs(ins):
    """One packed SX input for the symbols ``ins`` and its parts shaped as they are.

    A native call takes one dense input vector (each argument would cost a conversion);
    matrices are packed column-major.
    """
    vin = ca.SX.sym("vin", sum(i.numel() for i in ins))
    parts, k0 = [], 0
    for i in ins:
        parts.append(ca.reshape(vin[k0:k0 + i.numel()], i.size1(), i.size2()))
        k0 += i.numel()
    return vin, parts


# ----------------------------------------------------------------------------------------
# the native step loop: banded Cholesky + Newmark update + the compiled crane pass, in C
# ----------------------------------------------------------------------------------------
_KERNEL_SOURCE = NEWMARK_C + r"""
/* gantryctl coupled Newmark-RK4 step loop (see gantryctl/coupled.py, _KERNEL_SOURCE). */
typedef int (*cfun)(const double** arg, double** res, ci* iw, double* w, int mem);

/* pointer slots */
enum { P_L, P_FIRST, P_PERM, P_WORK, P_SP, P_SI, P_SX, P_F, P_X, P_IDX, P_Z, P_GS, P_PF, P_LO, P_HI, P_XN,
       P_VIN, P_FM, P_ARGM, P_RESM, P_IWM, P_WM, P_OUTM, P_FP, P_ARGP, P_RESP, P_IWP, P_WP, P_OUTP,
       P_OUTD, P_XC, P_Y0, P_HM, P_HC, P_Q1, P_B, P_NP, P_RP };
/* integer slots */
enum { I_N, I_KD, I_S_COLS, I_NS, I_NXC, I_NE, I_NPF, I_NNODES, I_O_XC, I_O_G4, I_O_Y0E, I_O_U0, I_O_U1,
       I_O_PF0, I_O_PF1, I_O_GE, I_O_T0, I_O_H, I_FUSED, I_PASSES, I_OC0, I_OC1, I_OC2, I_OC3, I_OC4,
       I_OC5, I_IX, I_IXD, I_IPHI, I_NOUT, I_LAW, I_E, I_LOADED, I_HASZ, I_K, I_EVERY, I_NI };
/* double slots */
enum { D_A0, D_A1, D_A2, D_A3, D_A4, D_A5, D_A6, D_A7, D_DT, D_LEN, D_FMAX, D_AMAX, D_VMAX, D_TAU, D_LAST0,
       D_LAST1, D_CF0, D_CF1, D_CF2, D_ND };

static double clip(double x, double lim) { return isinf(lim) ? x : fmin(fmax(x, -lim), lim); }

static double law(ci* I, double* D, double c, double v, double h) {
    double a;
    switch (I[I_LAW]) {
    case 0: return c;
    case 1: return clip(c, D[D_FMAX]);
    case 2: a = c; break;
    default: a = (c - v) / (D[D_TAU] == 0.0 ? h : fmax(D[D_TAU], h)); break;
    }
    a = clip(a, D[D_AMAX]);
    if (!isinf(D[D_VMAX])) a = fmin(fmax(a, (-D[D_VMAX] - v) / h), (D[D_VMAX] - v) / h);
    return a;
}

static void load_element(void** P, ci* I, int e) {
    double* vin = (double*)P[P_VIN];
    int npf = (int)I[I_NPF], ns = (int)I[I_NS], j;
    const double* pf = (const double*)P[P_PF] + (size_t)e * npf;
    const double* G = (const double*)P[P_GS] + (size_t)e * ns * ns;
    for (j = 0; j < npf; j++) { vin[I[I_O_PF0] + j] = pf[j]; vin[I[I_O_PF1] + j] = pf[j]; }
    for (j = 0; j < ns * ns; j++) vin[I[I_O_GE] + j] = G[j];
}

static void gather4(void** P, ci* I, int e) {
    double* vin = (double*)P[P_VIN];
    const double* X = (const double*)P[P_X];
    int n1 = (int)I[I_N] + 1, ns = (int)I[I_NS], j, r;
    const int* idx = (const int*)P[P_IDX] + (size_t)e * ns;
    for (j = 0; j < ns; j++)
        for (r = 0; r < 4; r++) vin[I[I_O_G4] + 4 * j + r] = X[(size_t)r * n1 + idx[j]];
}

static void gather_y0e(void** P, ci* I, int e) {
    double* vin = (double*)P[P_VIN];
    const double* y0 = (const double*)P[P_Y0];
    int ns = (int)I[I_NS], j;
    const int* idx = (const int*)P[P_IDX] + (size_t)e * ns;
    for (j = 0; j < ns; j++) vin[I[I_O_Y0E] + j] = y0[idx[j]];
}

static int call(void** P, int which) {
    cfun f = (cfun)(which ? P[P_FP] : P[P_FM]);
    if (which) return f((const double**)P[P_ARGP], (double**)P[P_RESP], (ci*)P[P_IWP], (double*)P[P_WP], 0);
    return f((const double**)P[P_ARGM], (double**)P[P_RESM], (ci*)P[P_IWM], (double*)P[P_WM], 0);
}

/* smallest root > thr of a t^2 + b t + c, or inf (gantryctl.coupled.first_root) */
static double first_root(double a, double b, double c, double thr) {
    double sgn = b >= 0 ? 1.0 : -1.0, disc = b * b - 4.0 * a * c, q, r, best = INFINITY;
    if (!(disc >= 0)) return INFINITY;
    q = -0.5 * (b + sgn * sqrt(fmax(disc, 0.0)));
    r = q / a;
    if (r > thr) best = r;
    r = c / q;
    if (r > thr && r < best) best = r;
    return best;
}

/* element holding x, or -1 off the beam / non-finite (TopBeamSupport.locate) */
static int locate(void** P, ci* I, double* D, double x) {
    const double* xn = (const double*)P[P_XN];
    int nn = (int)I[I_NNODES], lo, hi, e;
    double L = D[D_LEN];
    if (nn == 0) return 0;
    if (!isfinite(x)) return -1;
    if (!(-1e-9 * L <= x && x <= L * (1 + 1e-9))) return -1;
    lo = 0; hi = nn; /* searchsorted(xn, x, side="right") */
    while (lo < hi) { int mid = (lo + hi) / 2; if (xn[mid] <= x) lo = mid + 1; else hi = mid; }
    e = lo - 1;
    if (e < 0) e = 0;
    if (e > (int)I[I_NE] - 1) e = (int)I[I_NE] - 1;
    return e;
}

/* one crane pass on element e with its node crossing (CoupledStepper._crane_part); returns the
   element after the step or -1 (left the beam: the Python step reports it) */
static int crane_part(void** P, ci* I, double* D, int e, const double* xc) {
    double* vin = (double*)P[P_VIN];
    const double* o = (const double*)P[P_OUTP];
    const double* lo = (const double*)P[P_LO];
    const double* hi = (const double*)P[P_HI];
    int ix = (int)I[I_IX], ixd = (int)I[I_IXD], nxc = (int)I[I_NXC], e1, j;
    double dt = D[D_DT], xb, tau;
    if (call(P, 1)) return -2;
    if (lo[e] <= o[ix] && o[ix] < hi[e]) return e;
    e1 = locate(P, I, D, o[ix]);
    if (e1 < 0) return -1;
    xb = o[ix] >= hi[e] ? hi[e] : lo[e];
    /* gantryctl.coupled.crossing_time: quadratic prediction, one Newton step on the integrated path */
    tau = fmin(first_root(0.5 * D[D_LAST0], xc[ixd], xc[ix] - xb, 1e-9 * dt), dt);
    vin[I[I_O_H]] = tau;
    if (call(P, 1)) return -2;
    if (fabs(o[ixd]) * dt > 1e-12 * (hi[e] - lo[e])) {
        tau = fmin(fmax(tau - (o[ix] - xb) / o[ixd], 0.0), dt);
        vin[I[I_O_H]] = tau;
        if (call(P, 1)) return -2;
    }
    for (j = 0; j < nxc; j++) vin[I[I_O_XC] + j] = o[I[I_OC0] + j];
    gather4(P, I, e1);
    gather_y0e(P, I, e1);
    load_element(P, I, e1);
    vin[I[I_O_T0]] = tau;
    vin[I[I_O_H]] = dt - tau;
    if (call(P, 1)) return -2;
    vin[I[I_O_T0]] = 0.0;
    vin[I[I_O_H]] = dt;
    for (j = 0; j < nxc; j++) vin[I[I_O_XC] + j] = xc[j];
    load_element(P, I, e);
    gather_y0e(P, I, e);
    return e1;
}

/* q1 = y0 + Z_e c (stored Z_e) or y0 + A0^{-1} P_e c (a solve from the element's first row) */
static void apply_z(void** P, ci* I, int e, const double* c, double* q1) {
    int n = (int)I[I_N], n1 = n + 1, ns = (int)I[I_NS], r, j;
    const double* y0 = (const double*)P[P_Y0];
    if (I[I_HASZ]) {
        zc_rows(n1, ns, (const double*)P[P_Z] + (size_t)e * n1 * ns, c, y0, q1);
    } else {
        double* b = (double*)P[P_B];
        const int* idx = (const int*)P[P_IDX] + (size_t)e * ns;
        const int* perm = (const int*)P[P_PERM];
        int start = n;
        for (r = 0; r < n1; r++) b[r] = 0.0;
        for (j = 0; j < ns; j++) b[idx[j]] += c[j];
        /* the first permuted row holding a nonzero of the right-hand side */
        {
            const ci* ip = (const ci*)P[P_NP]; /* inverse permutation, n */
            for (j = 0; j < ns; j++) if (idx[j] < n && ip[idx[j]] < start) start = (int)ip[idx[j]];
        }
        if (start >= n) start = 0;
        band_solve(n, (const double*)P[P_L], (const ci*)P[P_RP], (const int*)P[P_FIRST], perm, (double*)P[P_WORK],
                   b, q1, start);
        q1[n] = 0.0;
        for (r = 0; r < n1; r++) q1[r] += y0[r];
        (void)perm;
    }
}

/* n steps of a compiled one-step Function of the packed input (x, c, h): X[k] = f(X[k-1], C[k], h) */
int gk_roll(void* fp, void* argv, void* resv, ci* iw, double* w, double* vin, const double* out, int nx, int nc,
            int n, const double* x0, const double* C, double h, double* X) {
    cfun f = (cfun)fp;
    int k, j;
    for (j = 0; j < nx; j++) vin[j] = x0[j];
    for (k = 0; k < n; k++) {
        for (j = 0; j < nc; j++) vin[nx + j] = C[(size_t)k * nc + j];
        vin[nx + nc] = h;
        if (f((const double**)argv, (double**)resv, iw, w, 0)) return 1 + k;
        for (j = 0; j < nx; j++) { X[(size_t)k * nx + j] = out[j]; vin[j] = out[j]; }
    }
    return 0;
}

/* gk_roll with its tables: T = (f, argv, resv, iw, w, vin, out, x0, C, X), I = (nx, nc) */
int gk_rollt(void** T, const ci* I, int n, double h) {
    return gk_roll(T[0], T[1], T[2], (ci*)T[3], (double*)T[4], (double*)T[5], (const double*)T[6], (int)I[0],
                   (int)I[1], n, (const double*)T[7], (const double*)T[8], h, (double*)T[9]);
}

/* status: 0 all steps done; 1 + j: step j (0-based) was not taken (the Python step must take it);
   -(1 + j): step j was taken and the state is non-finite or phi is out of range */
int gk_run(void** P, ci* I, double* D, int nsteps, const double* U9, const double* U1, const double* C3,
           double* rec, int rec_stride) {
    int n = (int)I[I_N], n1 = n + 1, ns = (int)I[I_NS], nxc = (int)I[I_NXC], i, j, k;
    double* X = (double*)P[P_X];
    double *q = X, *v = X + n1, *a = X + 2 * (size_t)n1, *an = X + 3 * (size_t)n1;
    double* vin = (double*)P[P_VIN];
    double* xc = (double*)P[P_XC];
    double* y0 = (double*)P[P_Y0];
    double* hm = (double*)P[P_HM];
    double* hc = (double*)P[P_HC];
    double* q1 = (double*)P[P_Q1];
    double* b = (double*)P[P_B];
    const double* F = (const double*)P[P_F];
    const int* Sp = (const int*)P[P_SP];
    const int* Si = (const int*)P[P_SI];
    const double* Sx = (const double*)P[P_SX];
    const double* lo = (const double*)P[P_LO];
    const double* hi = (const double*)P[P_HI];
    const int* outd = (const int*)P[P_OUTD];
    const double a0 = D[D_A0], a1 = D[D_A1], a2 = D[D_A2], a3 = D[D_A3], a4 = D[D_A4], a5 = D[D_A5],
                 a6 = D[D_A6], a7 = D[D_A7], dt = D[D_DT];
    const int ix = (int)I[I_IX], ixd = (int)I[I_IXD], iphi = (int)I[I_IPHI];
    const int oc0 = (int)I[I_OC0], oc1 = (int)I[I_OC1], oc2 = (int)I[I_OC2], oc3 = (int)I[I_OC3],
              oc4 = (int)I[I_OC4];
    double xc1[64];
    if (nxc > 64) return 1;
    for (k = 0; k < nsteps; k++) {
        int e = (int)I[I_E], e1 = e, it = 0, done = 0;
        double fin = 0.0;
        const double* o = 0;
        /* inputs at the RK4 stages and at the step end */
        if (C3) {
            double vv = xc[ixd];
            for (j = 0; j < 9; j++) vin[I[I_O_U0] + j] = 0.0;
            for (j = 0; j < 3; j++) vin[I[I_O_U0] + 3 * j] = law(I, D, C3[3 * k + j], vv, dt);
            vin[I[I_O_U1]] = vin[I[I_O_U0] + 6];
            vin[I[I_O_U1] + 1] = 0.0;
            vin[I[I_O_U1] + 2] = 0.0;
        } else {
            for (j = 0; j < 9; j++) vin[I[I_O_U0] + j] = U9[9 * k + j];
            for (j = 0; j < 3; j++) vin[I[I_O_U1] + j] = U1[3 * k + j];
        }
        if (I[I_LOADED] != e) { load_element(P, I, e); I[I_LOADED] = e; }
        for (j = 0; j < nxc; j++) vin[I[I_O_XC] + j] = xc[j];
        /* Newmark history terms and the constant part of the effective load, solved once */
        for (i = 0; i < n1; i++) {
            hm[i] = a0 * q[i] + a2 * v[i] + a3 * a[i];
            hc[i] = a1 * q[i] + a4 * v[i] + a5 * a[i];
        }
        /* [M C] (hm; hc): hm and hc are one array (hc = hm + n1), so a column index of S
           is an index into it */
        csr_affine(n1, Sp, Si, Sx, hm, F, b);
        band_solve(n, (const double*)P[P_L], (const ci*)P[P_RP], (const int*)P[P_FIRST], (const int*)P[P_PERM],
                   (double*)P[P_WORK], b, y0, 0);
        y0[n] = 0.0;
        for (i = 0; i < n1; i++) an[i] = a[i];
        gather_y0e(P, I, e);
        if (I[I_FUSED]) {
            gather4(P, I, e);
            if (call(P, 0)) return 1 + k;
            o = (const double*)P[P_OUTM];
            if (lo[e] <= o[ix] && o[ix] < hi[e]) { it = 1; done = 1; }
        }
        if (!done) {
            for (it = 0; it < (int)I[I_PASSES]; it++) {
                gather4(P, I, e);
                e1 = crane_part(P, I, D, e, xc);
                if (e1 < 0) { for (j = 0; j < nxc; j++) vin[I[I_O_XC] + j] = xc[j]; return 1 + k; }
                o = (const double*)P[P_OUTP];
                if (it + 1 < (int)I[I_PASSES]) {
                    apply_z(P, I, e1, o + oc3, q1);
                    for (i = 0; i < n1; i++) an[i] = a0 * q1[i] - hm[i];
                }
            }
            it = (int)I[I_PASSES] - 1;
        }
        for (j = 0; j < nxc; j++) xc1[j] = o[oc0 + j];
        /* q1 = y0 + Z_e c (four rows at a time), then the commit with the finiteness sum */
        if (I[I_HASZ]) zc_rows(n1, ns, (const double*)P[P_Z] + (size_t)e1 * n1 * ns, o + oc3, y0, q1);
        else apply_z(P, I, e1, o + oc3, q1);
        fin += nm_commit(n1, q1, hm, a0, a6, a7, q, v, a);
        q[n] = v[n] = a[n] = an[n] = 0.0;
        for (j = 0; j < nxc; j++) xc[j] = xc1[j];
        I[I_E] = e1;
        D[D_LAST0] = o[oc1 + ixd];
        D[D_LAST1] = o[oc2];
        D[D_CF0] = o[oc4]; D[D_CF1] = o[oc4 + 1]; D[D_CF2] = o[oc4 + 2];
        if (rec) {
            double* row = rec + (size_t)k * rec_stride;
            for (j = 0; j < nxc; j++) row[j] = xc[j];
            row[nxc] = D[D_LAST0];
            row[nxc + 1] = D[D_LAST1];
            row[nxc + 2] = D[D_CF0]; row[nxc + 3] = D[D_CF1]; row[nxc + 4] = D[D_CF2];
            for (j = 0; j < (int)I[I_NOUT]; j++) row[nxc + 5 + j] = q[outd[j]];
        }
        {
            int bad = 0;
            for (j = 0; j < nxc; j++) bad |= !isfinite(xc[j]);
            I[I_K] += 1;
            /* the swing angle is checked where the Python loop checks it: every I_EVERY levels */
            if (iphi >= 0 && I[I_K] % I[I_EVERY] == 0 && fabs(xc[iphi]) > 1.4835298641951802) bad = 1;
            if (!bad) bad = !isfinite(fin);
            if (bad) return -(1 + k);
        }
        (void)it; (void)ns;
    }
    return 0;
}
"""

def _kernel():
    """The compiled step-loop library (ctypes), or None without a C compiler.

    :data:`gantryctl.newmark.NEWMARK_C` (banded solves, the case-II Newmark loop) and the
    coupled loop, compiled once per machine with :data:`KERNEL_FLAGS` (see
    :func:`gantryctl.newmark.native_library`).
    """
    lib = native_library(_KERNEL_SOURCE, "gantry_kernel")
    if lib is not None and not hasattr(lib, "_gantry_typed"):
        vp = ctypes.c_void_p
        lib.gk_run.restype = ctypes.c_int
        lib.gk_run.argtypes = [vp, vp, vp, ctypes.c_int, vp, vp, vp, vp, ctypes.c_int]
        lib.gk_roll.restype = ctypes.c_int
        lib.gk_roll.argtypes = [vp, vp, vp, vp, vp, vp, vp, ctypes.c_int, ctypes.c_int, ctypes.c_int, vp, vp,
                                ctypes.c_double, vp]
        lib.gk_rollt.restype = ctypes.c_int
        lib.gk_rollt.argtypes = [vp, vp, ctypes.c_int, ctypes.c_double]
        _type_newmark(lib)
        lib._gantry_typed = True
    return lib


# ----------------------------------------------------------------------------------------
# the node-crossing rule (one for every simulator)
# ----------------------------------------------------------------------------------------
def _ops(*xs):
    """(if_else, fmin, fmax, sqrt, fabs) for floats, or CasADi's for symbolic arguments."""
    if any(isinstance(x, (ca.SX, ca.MX, ca.DM)) for x in xs):
        return ca.if_else, ca.fmin, ca.fmax, ca.sqrt, ca.fabs
    return (lambda c, a, b: a if c else b), min, max, lambda v: math.sqrt(v) if v >= 0.0 else math.nan, abs


def first_root(a, b, c, thr):
    """Smallest root greater than ``thr`` of ``a t^2 + b t + c`` (``inf`` if none).

    Branch-free in CasADi (SX/MX arguments) and plain floats alike; the roots are
    formed without cancellation (``q = -(b + sign(b) sqrt(b^2 - 4ac)) / 2``, roots
    ``q / a`` and ``c / q``), so ``a = 0`` gives the linear root.

    Parameters
    ----------
    a, b, c : float or casadi.SX or casadi.MX
        Coefficients.
    thr : float or casadi.SX or casadi.MX
        Roots at or below it do not count.

    Returns
    -------
    float or casadi expression
    """
    if_else, fmin, fmax, sqrt, _ = _ops(a, b, c, thr)
    sgn = if_else(b >= 0, 1.0, -1.0)
    disc = b * b - 4.0 * a * c
    q = -0.5 * (b + sgn * sqrt(fmax(disc, 0.0)))
    ok = disc >= 0

    def valid(num, den):
        if isinstance(den, (int, float)) and den == 0.0:
            return math.inf
        r = num / den
        if isinstance(r, float):
            return r if ok and r > thr else math.inf
        return if_else(ok * (r > thr), r, math.inf)

    return fmin(valid(q, a), valid(c, q))


def crossing_time(x_node, h, x0, v0, a0, advance, length=1.0):
    """Time after a step's start at which the trolley reaches the node ``x_node`` [s].

    The one node-crossing rule of the full-FE coupled pass and the reduced plant: the
    quadratic prediction from the step's start (the first root of
    ``x0 + v0 t + a0 t^2 / 2 = x_node``, at most ``h``), refined by one Newton step on
    the integrated trajectory: with ``(x_a, v_a) = advance(tau)``,
    ``tau <- clip(tau - (x_a - x_node) / v_a, 0, h)`` (skipped where the trolley is at
    rest, ``|v_a| h <= 1e-12 length``). The prediction is O(h^3) in position, the
    Newton step squares that error, so the split step keeps the integrator's order
    where the FE field's derivatives jump at the nodes. Pure: ``advance`` only
    integrates (floats in C-compiled passes, CasADi expressions in the reduced plant).

    Parameters
    ----------
    x_node : float or casadi expression
        Node position along the beam [m].
    h : float or casadi expression
        Step length [s].
    x0, v0, a0 : float or casadi expression
        Trolley position [m], speed [m/s] and acceleration [m/s^2] at the step's start.
    advance : callable
        ``advance(tau) -> (x, v)``: position [m] and speed [m/s] integrated from the
        step's start over ``tau`` on the element the trolley starts on.
    length : float or casadi expression
        Length scale of the rest test [m] (the element length).

    Returns
    -------
    float or casadi expression
        The crossing time in ``[0, h]`` [s].
    """
    if_else, fmin, fmax, _, fabs = _ops(x_node, h, x0, v0, a0)
    tau = fmin(first_root(0.5 * a0, v0, x0 - x_node, 1e-9 * h), h)
    xa, va = advance(tau)
    moving = fabs(va) * h > 1e-12 * length
    if isinstance(moving, bool):
        return min(max(tau - (xa - x_node) / va, 0.0), h) if moving else tau
    return if_else(moving, fmin(fmax(tau - (xa - x_node) / va, 0.0), h), tau)


#: Slots of the kernel's pointer (P), integer (I) and double (D) tables (see the C enums).
_P = ("L first perm work Sp Si Sx F X idx Z Gs PF lo hi xn vin fm argm resm iwm wm outm fp argp resp iwp wp "
      "outp outd xc y0 hm hc q1 b iperm rp").split()
_I = ("n kd s_cols ns nxc ne npf nnodes o_xc o_G4 o_y0e o_u0 o_u1 o_pf0 o_pf1 o_Ge o_t0 o_h fused passes "
      "oc0 oc1 oc2 oc3 oc4 oc5 ix ixd iphi nout law e loaded hasz k every").split()
_D = "a0 a1 a2 a3 a4 a5 a6 a7 dt length fmax amax vmax tau last0 last1 cf0 cf1 cf2".split()


class NativeRoll:
    """``n`` fixed steps of a compiled one-step Function in one native call, for any ``n``.

    ``step(x, c, h) -> x_next`` or ``step(x, c, h, p) -> x_next`` (dense column vectors
    ``x``, ``c`` and ``p``, scalar ``h``) has ``(x, c, h)`` packed into one input vector,
    is compiled once (cached on disk by :mod:`gantryctl.compiled`) and looped over in C
    (``gk_roll``): a sample of a controller costs one ctypes call, whatever its number of
    steps, and no CasADi interpretation. Parameters ``p`` are an input of the library,
    not constants in it, so one library serves every parameter value (a sweep over the
    payload compiles nothing new); each call points the library at the caller's ``p``.

    Parameters
    ----------
    step : casadi.Function
        The one-step Function.
    name : str
        Name of the compiled Function (a C identifier).
    flags : sequence of str, optional
        Compiler flags (default :data:`ROLL_FLAGS`).
    defer : bool, optional
        In a tiered process (:func:`gantryctl.compiled.tiered`), a library missing from
        the cache is compiled only after the process (``defer`` of
        :func:`gantryctl.compiled.library`) and this roll interprets: for small steps
        whose interpreted roll gives the same numbers.
    """

    def __init__(self, step, name, flags=None, defer=False):
        self.flags = ROLL_FLAGS if flags is None else tuple(flags)
        self.nx, self.nc = step.size1_in(0), step.size1_in(1)
        self.np = step.size1_in(3) if step.n_in() > 3 else 0
        xs = ca.MX.sym("vin", self.nx + self.nc + 1)
        args = [xs[:self.nx], xs[self.nx:self.nx + self.nc], xs[-1]]
        ins = [xs]
        if self.np:
            ps = ca.MX.sym("p", self.np)
            args.append(ps)
            ins.append(ps)
        self.fun = ca.Function(name, ins, [step(*args)])
        self._lib = _kernel()
        self._fut = _compiled.library(self.fun, self.flags, defer=defer) if self._lib is not None else None
        self._tables = None
        self._p = None

    def _bind(self):
        path = self._fut.result() if self._fut is not None else None
        if path is None:
            self._tables = False
            return
        dl, f, (n_arg, n_res, n_iw, n_w) = _compiled.load_function(path, self.fun.name())
        vin, out = np.zeros(self.nx + self.nc + 1), np.zeros(self.nx)
        argv, resv = (ctypes.c_void_p * n_arg)(), (ctypes.c_void_p * n_res)()
        argv[0], resv[0] = vin.ctypes.data, out.ctypes.data
        if self._p is not None:
            argv[1] = self._p.ctypes.data
        iw, w = np.zeros(n_iw, dtype=np.int64), np.zeros(n_w)
        self._keep = (dl, vin, out, argv, resv, iw, w)
        self._argv = argv
        self._x0 = np.zeros(self.nx)
        self._I = np.array([self.nx, self.nc], dtype=np.int64)
        self._T = (ctypes.c_void_p * 10)(ctypes.cast(f, ctypes.c_void_p).value, ctypes.addressof(argv),
                                         ctypes.addressof(resv), iw.ctypes.data, w.ctypes.data, vin.ctypes.data,
                                         out.ctypes.data, self._x0.ctypes.data, None, None)
        self._Ta, self._Ia = ctypes.addressof(self._T), self._I.ctypes.data
        self._grow(16)
        self._tables = True

    def _use(self, p):
        """Point the library's parameter input at ``p`` (kept alive while in use)."""
        if not self.np:
            return
        if p is None or p.dtype != np.float64 or p.size != self.np or not p.flags.c_contiguous:
            raise ValueError(f"{self.fun.name()} takes a contiguous float vector p of {self.np} parameters")
        if p is not self._p:
            self._p = p
            if self._tables:
                self._argv[1] = p.ctypes.data

    def _grow(self, n):
        self._X = np.zeros((n, self.nx))
        self._C = np.zeros((n, self.nc))
        self._T[8], self._T[9] = self._C.ctypes.data, self._X.ctypes.data

    @property
    def native(self):
        """True when the compiled loop is available (else :meth:`__call__` interprets)."""
        if self._tables is None:
            self._bind()
        return self._tables is not False

    def step1(self, x0, c, h, p=None):
        """One step from ``x0`` with input ``c`` (compiled loop only): a view of ``(1, nx)``.

        Parameters
        ----------
        x0 : ndarray, shape (nx,)
            Start state.
        c : float or ndarray, shape (nc,)
            Input of the step.
        h : float
            Step length [s].
        p : ndarray, shape (np,), optional
            Parameters (required when the step takes them).

        Returns
        -------
        ndarray
        """
        self._use(p)
        self._C[0] = c
        self._x0[:] = x0
        if self._lib.gk_rollt(self._Ta, self._Ia, 1, h):
            raise SimulationError("the compiled step failed", field="state", value="step 0", expected="finite states")
        return self._X[:1]

    def __call__(self, x0, C, h, p=None):
        """States after each of the ``n`` steps, shape ``(n, nx)``.

        Parameters
        ----------
        x0 : ndarray, shape (nx,)
            Start state.
        C : ndarray, shape (nc, n)
            Inputs of each step.
        h : float
            Step length [s].
        p : ndarray, shape (np,), optional
            Parameters (required when the step takes them).

        Returns
        -------
        ndarray
            A view of the roll's own buffer (copy what you keep).
        """
        n = C.shape[1]
        self._use(p)
        if not self.native:
            X = np.zeros((n, self.nx))
            x = np.asarray(x0, dtype=float).ravel()
            extra = [p] if self.np else []
            for k in range(n):
                x = np.asarray(self.fun(np.concatenate([x, C[:, k], [h]]), *extra)).ravel()
                X[k] = x
            return X
        if self._X.shape[0] < n:
            self._grow(max(n, 2 * self._X.shape[0]))
        self._C[:n] = C.T
        self._x0[:] = x0
        status = self._lib.gk_rollt(self._Ta, self._Ia, n, h)
        if status:
            raise SimulationError("the compiled step failed", field="state", value=f"step {status - 1}",
                                  expected="finite states")
        return self._X[:n]


class NativeMap:
    """``fun(row, p)`` over the rows of a matrix in one native call.

    The roll loop of :class:`NativeRoll` with nothing carried from step to step: each
    "step" reads its row and writes its output row. Post-processing (accelerations, drive
    forces, energies, contact points over a whole record) is then one ctypes call, with
    no CasADi ``map`` to build per record length.

    Parameters
    ----------
    fun : casadi.Function
        ``(row, p, h) -> out``: dense vectors ``row`` and ``p``, a scalar ``h`` (the time
        step, for laws that need it).
    name : str
        Name of the compiled Function (a C identifier).
    native : bool, optional
        False evaluates ``fun`` in CasADi's interpreter (``map``): the reference path.
    defer : bool, optional
        See :class:`NativeRoll`: a tiered process interprets instead of compiling.
    """

    def __init__(self, fun, name, native=True, defer=False):
        self.fun = fun
        self.n_out = fun.size1_out(0)
        self.roll = None
        if native:
            y, r, h = ca.MX.sym("y", self.n_out), ca.MX.sym("r", fun.size1_in(0)), ca.MX.sym("h")
            p = ca.MX.sym("p", fun.size1_in(1))
            self.roll = NativeRoll(ca.Function(f"{name}_row", [y, r, h, p], [fun(r, p, h)]), name, defer=defer)

    def __call__(self, R, p, h=0.0):
        """Outputs of each row of ``R`` (shape ``(n, n_in)``): an array ``(n, n_out)``.

        Parameters
        ----------
        R : ndarray, shape (n, n_in)
            Rows.
        p : ndarray
            Parameters (contiguous float vector).
        h : float, optional
            Time step [s].

        Returns
        -------
        ndarray
        """
        R = np.asarray(R, dtype=float)
        n = R.shape[0]
        if n == 0:
            return np.zeros((0, self.n_out))
        if self.roll is None or not self.roll.native:
            return np.asarray(self.fun.map(n)(R.T, np.repeat(p[:, None], n, axis=1), h)).T.reshape(n, self.n_out)
        return np.array(self.roll(np.zeros(self.n_out), R.T, float(h), p))


_SHARED = {}
_SHARED_LOCK = threading.Lock()


def shared(key, build, *, per_thread=True):
    """One object per structural ``key`` (and thread): compiled rolls and maps, reused.

    A roll's buffers are its own, so each thread gets its own object; the library under
    it is loaded once. Parameter values are not part of the key (they are inputs of the
    compiled code), so every run of a sweep shares one object.

    Parameters
    ----------
    key : hashable
        The structure: which equations (the model objects themselves, hashed by identity,
        so a key never outlives or aliases its model), which drive limits are finite,
        which method.
    build : callable
        ``build() -> object`` when the key is new.
    per_thread : bool, optional
        False shares the object between threads (immutable ones: Functions).

    Returns
    -------
    object
    """
    k = (key, threading.get_ident()) if per_thread else (key,)
    with _SHARED_LOCK:
        obj = _SHARED.get(k)
    if obj is None:
        obj = build()
        with _SHARED_LOCK:
            if len(_SHARED) >= 128:
                _SHARED.pop(next(iter(_SHARED)))
            obj = _SHARED.setdefault(k, obj)
    return obj


# ----------------------------------------------------------------------------------------
# support maps: where the crane touches the structure
# ----------------------------------------------------------------------------------------
class TopBeamSupport:
    """The top-beam element under the trolley as the crane's support.

    Parameters
    ----------
    model : FEModel
        Assembled frame whose top beam runs along +x with local y vertical
        (``vecxz = z``), as :func:`gantryctl.eom.element_field` assumes.

    Attributes
    ----------
    n_s : int
        Support coordinates per position (12 element DOFs).
    dofs : ndarray of int, shape (n_top, 12)
        Free-DOF index of each element DOF (-1 where restrained).
    x_nodes : ndarray
        Top-beam node positions along it [m].
    """

    def __init__(self, model: FEModel):
        fr = model.frame
        R = element_rotations(fr)[fr.top_beam]
        if not np.allclose(R, np.eye(3)[None], atol=1e-9):
            raise GantryError("the crane model needs a top beam along +x with local y up (vecxz along z)",
                              field="frame.top_beam", value="rotated top-beam elements",
                              expected="top-beam local axes equal to the global x, y, z")
        self.model = model
        self.n_s = 12
        self.field = element_field()
        self.x_nodes = np.asarray(fr.top_beam_x, dtype=float)
        self.length = float(self.x_nodes[-1])
        self.lengths = np.diff(self.x_nodes)
        self.dofs = model.free_index(model.element_dofs[fr.top_beam])
        self.n_elements = len(fr.top_beam)
        # element e holds x in [lo, hi); the last one holds the right end too, and
        # anything outside [lo[0], hi[-1]) goes to locate(), which reports it
        self.x_nodes_lo = self.x_nodes[:-1].copy()
        self.x_nodes_hi = self.x_nodes[1:].copy()
        self.x_nodes_hi[-1] = self.length * (1 + 1e-9)

    def locate(self, x, t=None):
        """Index of the top-beam element holding position ``x`` [m] (right-continuous)."""
        if not math.isfinite(x):
            when = "" if t is None else f" at t = {t:.4g} s"
            raise SimulationError(f"the state became non-finite{when}", field="x_T", value=float(x),
                                  expected="finite values (reduce dt?)")
        if not (-1e-9 * self.length <= x <= self.length * (1 + 1e-9)):
            when = "" if t is None else f" at t = {t:.4g} s"
            raise SimulationError(f"the trolley left the top beam{when}", field="x_T", value=float(x),
                                  expected=f"0 <= x_T <= {self.length:g} m")
        e = int(np.searchsorted(self.x_nodes, x, side="right")) - 1
        return min(max(e, 0), self.n_elements - 1)

    def params(self, e):
        """Field parameters ``(x0, L)`` of element ``e`` [m]."""
        return np.array([self.x_nodes[e], self.lengths[e]])

    def shapes(self, e, x):
        """``N, N', N''`` (3, 12) at position ``x`` on element ``e`` (global = local axes)."""
        L = self.lengths[e]
        return shape_functions((x - self.x_nodes[e]) / L, L)


class DirectSupport:
    """A support whose coordinates are structure DOFs themselves (e.g. a mass-spring).

    Parameters
    ----------
    dofs : sequence of int
        Structure DOF moved by each support axis.
    axes : str
        The global directions those DOFs move the trolley along ('x', 'y', 'z' subset).
    """

    def __init__(self, dofs, axes="y"):
        self.n_s = len(axes)
        if len(dofs) != self.n_s:
            raise GantryError("one structure DOF per support axis", field="dofs", value=list(dofs),
                              expected=f"{self.n_s} indices for axes {axes!r}")
        self.field = direct_field(axes)
        self.dofs = np.asarray([list(dofs)], dtype=int)
        self.n_elements = 1
        self.length = math.inf
        self.x_nodes_lo = np.array([-np.inf])
        self.x_nodes_hi = np.array([np.inf])
        N = np.zeros((3, self.n_s))
        for j, a in enumerate(axes):
            N["xyz".index(a), j] = 1.0
        self._N = N

    def locate(self, x, t=None):
        """Always 0: one support for every trolley position."""
        return 0

    def params(self, e):
        """No field parameters."""
        return np.zeros(0)

    def shapes(self, e, x):
        """Constant interpolation (the support translates rigidly)."""
        z = np.zeros_like(self._N)
        return self._N, z, z


def stage_inputs(inputs, n_steps, dt):
    """Drive values at the RK4 stage times of every step, shape (n_steps, 3, 3).

    Stage 1 takes the right limit at the step's start, stages 2-3 the midpoint, stage 4
    the left limit at its end (``t + dt - eps``): a drive that jumps on the time grid is
    then integrated as the piecewise-smooth function it is, while a smooth drive is
    sampled where RK4 wants it.

    Parameters
    ----------
    inputs : callable
        ``inputs(t) -> (u0, f_z, f_h)``.
    n_steps : int
        Number of steps.
    dt : float
        Time step [s].
    """
    eps = 1e-9 * dt
    t = np.arange(n_steps) * dt
    times = np.stack([t + eps, t + 0.5 * dt, t + dt - eps], axis=1).ravel()
    return np.array([inputs(tt) for tt in times.tolist()], dtype=float).reshape(n_steps, 3, 3)


def rk4_dt_limit(params: CraneParams, rigid_cable=False, trolley="force"):
    """Largest stable RK4 step for the crane's fastest mode [s].

    RK4's stability region reaches 2.78 on the imaginary axis. In the staggered scheme
    the support is prescribed during the crane step, so the crane's modes are the
    pendulum, ``sqrt(g/l (1 + m_p/m_T))`` with a free trolley or ``sqrt(g/l)`` with a
    prescribed one, and the cable's axial mode ``sqrt(k / m_p)``.

    Parameters
    ----------
    params : CraneParams
        Crane parameters.
    rigid_cable : bool
        True: no cable mode.
    trolley : {"force", "acceleration"}
        Free (force-driven) or prescribed trolley.
    """
    w = math.sqrt(params.g / params.l_p * ((1 + params.m_p / params.m_T) if trolley == "force" else 1.0))
    if not rigid_cable and math.isfinite(params.k):
        w = max(w, math.sqrt(params.k / params.m_p))
    return 2.78 / w


# ----------------------------------------------------------------------------------------
# results
# ----------------------------------------------------------------------------------------
#: Crane state names in the order of the internal record (a reduced model leaves some out).
_CRANE_NAMES = ("x_T", "theta", "phi", "delta", "x_T_dot", "theta_dot", "phi_dot", "delta_dot")


# ----------------------------------------------------------------------------------------
# the coupled simulator
# ----------------------------------------------------------------------------------------
class CoupledSimulator:
    """Trolley with a (rigid or elastic) pendulum on a linear structure.

    Parameters
    ----------
    M, C, K : sparse matrix, shape (n, n)
        Structure mass [kg], damping [N s/m] and stiffness [N/m] on its free DOFs.
    support : TopBeamSupport or DirectSupport
        Where the trolley touches the structure.
    params : CraneParams
        Trolley, payload and cable.
    dt : float
        Time step [s] (Newmark and RK4 alike).
    rigid_cable, planar : bool
        Crane model reductions.
    trolley : {"force", "acceleration"}
        Whether the first input is the drive force f_x [N] or a prescribed trolley
        acceleration a_x [m/s^2] (a stationary trolley is ``a_x = 0``).
    coupling : {"corrected", "thesis", "iterated"}
        Passes of the stagger per step: one (the thesis scheme of Sec. 4.5, first
        order), two (predictor-corrector, second order; default) or to a fixed point.
    beta, gamma : float
        Newmark parameters.
    tol : float
        Iterated coupling: relative change of the crane state that ends the iteration.
    max_iter : int
        Iterated coupling: iteration cap per step (a :class:`SimulationError` if reached).
    output_dofs : sequence of int, optional
        Free-DOF indices to record.
    output_names : sequence of str, optional
        Their labels.
    F_ext : ndarray, shape (n,), optional
        Constant external load on the structure (e.g. its own weight) [N].
    compile : bool
        Compile the crane's step Function to native code (cached; see
        :mod:`gantryctl.compiled`). False keeps CasADi's interpreter.
    moving_mass : {"effective", "total"}
        What Newmark treats implicitly: the exact linearisation of the crane force in the
        support motion ("effective", whose mass part is the crane's instantaneous
        effective mass), or the thesis' moving mass ``(m_T + m_p) N^T N`` with its
        Coriolis and centrifugal blocks ("total"; the staggered scheme is then unstable
        for an elastic cable, see docs/coupled.md).
    implicit : {"mass", "full"}
        With ``moving_mass="effective"``: keep only the effective mass implicit ("mass",
        half the work per pass) or also the force's velocity and displacement Jacobians
        ("full").
    solver : {"auto", "banded", "dense"}
        How Newmark's constant matrix is solved (see :class:`MovingNewmark`). ``"banded"``
        runs the whole step loop natively (banded Cholesky, Newmark update and the
        compiled crane pass in one C loop; thesis and corrected couplings), linear in the
        DOFs. ``"auto"`` (default) keeps the legacy dense inverse and the NumPy loop up to
        :data:`DENSE_MAX` DOFs, which the golden trajectories pin bit for bit (their
        ``delta_dot`` of the slow harmonic case sits at the round-off floor: one ulp moves
        it by 1.5e-9 of its scale), and the native banded loop above.
    """

    def __init__(self, M, C, K, support, params: CraneParams, dt, *, rigid_cable=False, planar=False,
                 trolley="force", coupling="corrected", beta=0.25, gamma=0.5, tol=1e-10, max_iter=20,
                 output_dofs=(), output_names=(), F_ext=None, compile=True, moving_mass="effective",
                 implicit="mass", solver="auto"):
        if coupling not in COUPLINGS:
            raise GantryError("unknown coupling", field="coupling", value=coupling,
                              expected=", ".join(COUPLINGS))
        self.dt = check_positive("dt", dt, unit="s")
        lim = rk4_dt_limit(params, rigid_cable, trolley)
        if self.dt > lim:
            raise GantryError("time step too large for RK4 on the crane's fastest mode", field="dt",
                              value=self.dt, expected=f"dt <= {lim:.4g} s for these crane parameters")
        self.params = params
        self.support = support
        self.coupling = coupling
        self.tol, self.max_iter = float(tol), int(max_iter)
        self.crane_model = build_crane_model(support.field, rigid_cable=rigid_cable, planar=planar,
                                             trolley=trolley)
        cm = self.crane_model
        self.nm = MovingNewmark(M, C, K, self.dt, support.dofs, beta, gamma, solver=solver,
                                z_max_bytes=Z_MAX_BYTES)
        self.n = self.nm.n
        self.F_ext = np.zeros(self.n) if F_ext is None else np.asarray(F_ext, dtype=float)
        self.p_crane = cm.pack_params(params, np.zeros(cm.field.n_params))[:len(params.as_vector())]
        self.m_move = params.m_T + params.m_p
        self.out_dofs = np.asarray(output_dofs, dtype=int)
        self.out_names = tuple(output_names) if output_names else tuple(f"dof{d}" for d in self.out_dofs)
        self.trolley = trolley
        self.compile = compile
        if moving_mass not in ("effective", "total"):
            raise GantryError("unknown implicit moving-mass model", field="moving_mass", value=moving_mass,
                              expected="effective or total")
        self.moving_mass = moving_mass
        if implicit not in ("mass", "full"):
            raise GantryError("unknown implicit treatment", field="implicit", value=implicit, expected="mass or full")
        self.implicit = implicit
        self._build_step()

    def _build_step(self):
        """Build (or fetch from the process cache) the compiled coupling pass."""
        cm = self.crane_model
        key = (cm.field.cache_key, cm.options,
               self.p_crane.size, self.moving_mass, self.m_move if self.moving_mass == "total" else None,
               self.implicit, self.compile, self.coupling == "corrected")
        hit = _PASS_CACHE.get(key)
        if hit is None:
            hit = self._build_pass()
            _PASS_CACHE[key] = hit
        self._pass_fn, self._in_sizes, self._out_sizes, self._fused_fn, self._pass_funs = hit
        self._rhs_fn = cm.crane_rhs

    def _build_pass(self):
        """Compile the crane half of one coupling pass into a single native call.

        One call does the RK4 crane step over ``[t + t0, t + t0 + h]`` (the whole step, or
        one side of a node crossing) on the element it is given, evaluates the crane at
        the new time on the force element, and returns what Newmark needs there: the
        Woodbury-corrected load ``c_e`` of the moving element, so that
        ``q1 = y0 + Z_e c_e`` (see :class:`MovingNewmark`), and the contact force.

        Input vector: ``xc, G4 (4 x n_s), y0_e (n_s), u0 (3 x 3), u1, pf0, pf1,
        Ge (n_s x n_s), p_crane, P (8 x 4), t0, h, dt, a0, a1`` (matrices column-major).
        ``G4`` holds the element's rows of (q, v, a, a_new); ``P`` maps them to the support
        path at t (``s, sd, sdd_step``) and to ``s1, sd1, sdd1`` predicted at t + dt and
        ``hm, hc`` (Newmark's history terms) for the effective load (see :meth:`run`).
        Output vector: ``xc1, xc_dot1, f_drive, c_e, F_contact``.

        Returns
        -------
        tuple
            ``(pass, input sizes, output sizes, fused pass, (flat, flat2))``: the native
            callables of one pass and of both passes of the corrected scheme fused (None
            for the other couplings), the sizes of the packed input's and output's parts,
            and the two packed CasADi Functions (as :class:`~gantryctl.compiled.Recipe`,
            built on a cache miss only, for the built-in support fields).
        """
        cm = self.crane_model
        tag = "".join(ch if ch.isalnum() else "x" for ch in cm.field.name)
        names = (f"gantry_pass_{tag}_{cm.n_xc}", f"gantry_fused_{tag}_{cm.n_xc}")
        sizes_in = [i.numel() for i in self._pass_symbols().values()]
        sizes_out = [cm.n_xc, cm.n_xc, 1, cm.n_s, 3]
        if cm.field.key and type(self) is CoupledSimulator and pass_sources(cm) is not None:
            flat, flat2 = self._pass_recipes(names, sum(sizes_in), sum(sizes_out))
        else:  # a custom field (known by its object only) or a subclass's own graph: no recipe
            flat, flat2 = self._pass_graphs(names)
        fused = _native_pass(flat2, self.compile) if self.coupling == "corrected" else None
        return _native_pass(flat, self.compile), sizes_in, sizes_out, fused, (flat, flat2)

    def _pass_recipes(self, names, n_in, n_out):
        """The two packed passes as :class:`~gantryctl.compiled.Recipe`: built on a cache miss only.

        Their key is the structure the graphs are built from (field, crane options, sizes,
        implicit treatment, moving mass) and the bytes of :func:`pass_sources`; both graphs
        are built together the first time either is needed.

        Parameters
        ----------
        names : tuple of str
            Names of the single and of the fused pass.
        n_in, n_out : int
            Sizes of their packed input and output.

        Returns
        -------
        tuple of Recipe
            The single and the fused pass.
        """
        cm = self.crane_model
        # the graph builders read only these attributes: a bare stand-in keeps the recipe
        # from holding this simulator's frame matrices alive in the process cache
        spec = object.__new__(type(self))
        spec.__dict__.update(crane_model=cm, p_crane=self.p_crane, moving_mass=self.moving_mass,
                             m_move=self.m_move, implicit=self.implicit)
        built = []

        def build(i):
            if not built:
                built.extend(spec._pass_graphs(names))
            return built[i]

        parts = (cm.field.cache_key, cm.field.n_s, tuple(cm.field.param_names), cm.options, self.p_crane.size,
                 self.moving_mass, repr(self.m_move) if self.moving_mass == "total" else None, self.implicit)
        sources = pass_sources(cm)
        return tuple(_compiled.Recipe(nm_, parts + (which,), (lambda i=i: build(i)), n_in, n_out, sources)
                     for i, (nm_, which) in enumerate(zip(names, ("pass", "fused"))))

    def _pass_graphs(self, names):
        """Build the two packed CasADi Functions: one pass, and both passes of the corrected scheme fused.

        Parameters
        ----------
        names : tuple of str
            Their names.

        Returns
        -------
        flat, flat2 : casadi.Function
            One packed input vector, one packed output vector each.
        """
        sym = self._pass_symbols()
        ins = list(sym.values())
        fn = ca.Function("gantry_pass", ins, [self._pass_outputs(sym, self._support_rhs())])
        vin, parts = _packed_inputs(ins)
        # common-subexpression elimination: fewer instructions in the compiled pass
        flat = ca.Function(names[0], [vin], [ca.cse(ca.densify(fn(*parts)))])
        flat2 = ca.Function(names[1], [vin], [ca.cse(ca.densify(fn(*self._second_pass_inputs(fn, sym, parts))))])
        return flat, flat2

    def _pass_symbols(self):
        """The pass's inputs as SX symbols, in the packed input's order (name -> symbol)."""
        cm = self.crane_model
        nxc, ns, npf = cm.n_xc, cm.n_s, cm.field.n_params
        SX = ca.SX
        return {"xc": SX.sym("xc", nxc), "G4": SX.sym("G4", 4, ns), "y0e": SX.sym("y0e", ns),
                "u0": SX.sym("u0", 3, 3),  # columns: the inputs at the RK4 stages
                "u1": SX.sym("u1", 3), "pf0": SX.sym("pf0", npf), "pf1": SX.sym("pf1", npf),
                "Ge": SX.sym("Ge", ns, ns), "pc": SX.sym("pc", self.p_crane.size), "P": SX.sym("P", 8, 4),
                "t0": SX.sym("t0"), "h": SX.sym("h"), "dt": SX.sym("dt"), "a0": SX.sym("a0"), "a1": SX.sym("a1")}

    def _shapes(self):
        """``(x, pf) -> (N, N', N'')`` (3 x n_s each) of the support field, from the field itself."""
        return self.crane_model.field.shapes()

    @property
    def _point_form(self):
        """True: the crane is evaluated on the contact point's motion (beam-element fields)."""
        return self.crane_model.n_s > 3

    def _support_rhs(self):
        """``rhs(xc, s, sd, sdd, u, pc, pf) -> (xc_dot, F, f_drive)``: the crane on the support.

        A beam-element field (``n_s > 3``) is seen by the crane only through the contact
        point: the support coordinates become its displacement, slope and curvature and
        their rates (``N s, N' s, N'' s``, see :func:`gantryctl.eom.point_field`), and
        ``F`` is the force on the point (``f_s = N^T F``). The same equations as the crane
        differentiated through the 12 element DOFs, in about a third of the instructions.
        Other fields keep :attr:`CraneModel.crane_rhs`, and ``F`` is ``f_s``.
        """
        cm = self.crane_model
        if not self._point_form:
            return lambda x, s, sd, sdd, u, pc, pf: cm.crane_rhs(x, s, sd, sdd, u, ca.vertcat(pc, pf))
        pm = build_crane_model(point_field(), options=cm.options)
        shapes = self._shapes()
        ix = cm.crane_state_names.index("x_T")

        def rhs(x, s, sd, sdd, u, pc, pf):
            x_T = x[ix]
            Ns = shapes(x_T, pf)

            def point(v):
                return ca.vertcat(*(ca.mtimes(D, v) for D in Ns))

            xcd, f, drive = pm.crane_rhs(x, point(s), point(sd), point(sdd), u, ca.vertcat(pc, x_T))
            return xcd, f[:3], drive

        return rhs

    def _pass_outputs(self, sym, rhs):
        """The packed output ``xc1, xc_dot1, f_drive, c_e, F_contact`` of one pass."""
        G = ca.mtimes(sym["P"], sym["G4"])
        xc1 = self._crane_step(sym, rhs, G)
        force = self._force_function(rhs)
        xcd1, drive, c_e, F_pt = force(xc1, *(G[i, :].T for i in range(3, 8)), sym["y0e"], sym["u1"], sym["pf1"],
                                       sym["Ge"], sym["pc"], sym["a0"], sym["a1"])
        return ca.vertcat(*[ca.vec(o) for o in (xc1, xcd1, drive, c_e, F_pt)])

    @staticmethod
    def _crane_step(sym, rhs, G):
        """RK4 of the crane over ``[t0, t0 + h]`` on the step's support path.

        The support follows the step's constant-acceleration path from the rows
        ``(s, sd, sdd_step)`` of ``G``; the inputs are sampled at the stage times (a
        zero-order hold would make smooth drives first order).
        """
        s0, sd0, sdd0 = G[0, :].T, G[1, :].T, G[2, :].T
        t0, h, u0 = sym["t0"], sym["h"], sym["u0"]
        c_rk = tableau("rk4")[2]

        def f(x, i):
            tt = t0 + c_rk[i] * h
            u = u0[:, RK4_STAGE_SAMPLE[i]]
            return rhs(x, s0 + tt * sd0 + 0.5 * tt**2 * sdd0, sd0 + tt * sdd0, sdd0, u, sym["pc"], sym["pf0"])[0]

        return rk_step(f, sym["xc"], h)

    def _force_function(self, rhs):
        """``force_part``: the crane at the step's end on the force element, and its load ``c_e``.

        Built on symbols (the Jacobians need them) and then applied to the predicted
        motion. The moving terms ``U V`` are kept implicit in Newmark (on its left-hand
        side), so the explicit load adds them back at the predicted motion; Woodbury then
        gives ``q1 = y - Z_e W y_e`` with ``y = y0 + Z_e b_e``, ``y_e = y0_e + G_e b_e``.
        """
        cm = self.crane_model
        nxc, ns, npf = cm.n_xc, cm.n_s, cm.field.n_params
        SX = ca.SX
        xcs = SX.sym("xc1", nxc)
        s1, sd1, sdd1, hm, hc, y0e = (SX.sym(nm_, ns) for nm_ in ("s1", "sd1", "sdd1", "hm", "hc", "y0e"))
        u1, pf1, Ge, pc = SX.sym("u1", 3), SX.sym("pf1", npf), SX.sym("Ge", ns, ns), SX.sym("pc", self.p_crane.size)
        a0, a1c = SX.sym("a0"), SX.sym("a1")
        xcd1, F, drive = rhs(xcs, s1, sd1, sdd1, u1, pc, pf1)
        names = cm.crane_state_names
        x1, xd1 = xcs[names.index("x_T")], xcs[names.index("x_T_dot")]
        N, dN, ddN = self._shapes()(x1, pf1)
        Vm, Vc, Vk, U, g, F_pt = self._implicit_blocks(F, (s1, sd1, sdd1), (N, dN, ddN), xd1,
                                                      xcd1[names.index("x_T_dot")])
        r = U.size2()
        # f_s = U g holds the moving terms at the predicted motion; Newmark keeps them
        # implicit, so add them back here (U V goes on the left-hand side)
        b_e = ca.mtimes(U, g + ca.mtimes(Vm, sdd1 + hm) + ca.mtimes(Vc, sd1 + hc) + ca.mtimes(Vk, s1))
        B = Vk + a0 * Vm + a1c * Vc
        # W y_e with W = U (I + B G_e U)^{-1} B applied right to left: an r x r solve of one
        # right-hand side, W itself (n_s x n_s) never formed
        cap = SX.eye(r) + ca.mtimes(B, ca.mtimes(Ge, U))
        c_e = b_e - ca.mtimes(U, ca.solve(cap, ca.mtimes(B, y0e + ca.mtimes(Ge, b_e))))
        return ca.Function("force_part", [xcs, s1, sd1, sdd1, hm, hc, y0e, u1, pf1, Ge, pc, a0, a1c],
                           [xcd1, drive, c_e, F_pt])

    def _implicit_blocks(self, F, motion, shapes, xd1, xdd1):
        """The moving terms Newmark keeps implicit, factored as ``U (Vm sdd + Vc sd + Vk s)``.

        Returns ``(Vm, Vc, Vk, U, g, F_contact)``, the crane force on the support being
        ``f_s = U g``. ``moving_mass="total"``: the thesis' arrangement, ``(m_T + m_p)``
        riding on the frame as a moving mass with its Coriolis and centrifugal blocks (Eq. 12-16; unstable with an elastic cable, whose payload is
        not rigidly there). ``"effective"``: the exact linearisation of the crane force in
        the support motion; ``-dF/dsdd`` is the crane's instantaneous effective mass (Schur
        complement: ``m_T + m_p`` for a rigid cable, about ``m_T`` for an elastic one,
        ~0 along x for a free-rolling trolley); with ``implicit="mass"`` the velocity and
        displacement dependence stays explicit.
        """
        s1, sd1, sdd1 = motion
        N, dN, ddN = shapes
        ns = s1.numel()
        m = self.m_move
        if self.moving_mass == "total":
            Vm, Vc, Vk = m * N, (2 * m * xd1) * dN, m * (xd1**2 * ddN + xdd1 * dN)
        else:
            Vm = -ca.jacobian(F, sdd1)
            if self.implicit == "full":
                Vc, Vk = -ca.jacobian(F, sd1), -ca.jacobian(F, s1)
            else:
                Vc, Vk = ca.SX.zeros(Vm.size1(), ns), ca.SX.zeros(Vm.size1(), ns)
        if self._point_form:
            # the crane touches at a point: every block is N^T V (F is already the point force)
            return Vm, Vc, Vk, N.T, F, F
        if self.moving_mass == "total":
            Vm, Vc, Vk = (ca.mtimes(N.T, X) for X in (Vm, Vc, Vk))
        return Vm, Vc, Vk, ca.SX.eye(ns), F, ca.mtimes(N, F)

    @staticmethod
    def _second_pass_inputs(fn, sym, parts):
        """The inputs of the corrected scheme's second pass, as expressions of the first's.

        The second pass needs only the moving element's rows of the first pass's Newmark
        solution: ``q1_e = y0_e + G_e c_e`` and ``a_new_e = a0 q1_e - hm_e``
        (``hm = a0 q + a2 v + a3 a``), which replace the ``a_new`` row of ``G4``.
        """
        pr = dict(zip(sym, parts))
        nxc, ns = sym["xc"].numel(), sym["y0e"].numel()
        c1 = fn(*parts)[2 * nxc + 1:2 * nxc + 1 + ns]
        G4 = pr["G4"]
        hm_e = ca.mtimes(pr["P"][6, :], G4).T
        a_new = pr["a0"] * (pr["y0e"] + ca.mtimes(pr["Ge"], c1)) - hm_e
        out = list(parts)
        out[list(sym).index("G4")] = ca.vertcat(G4[0:3, :], a_new.T)
        return out

    def static_state(self, x_T, xc0, u0=None):
        """Frame deflection under the crane at rest at ``x_T`` (fixed-point passes).

        Parameters
        ----------
        x_T : float
            Trolley position [m].
        xc0 : array_like
            Crane state at rest.
        u0 : array_like, optional
            Inputs at t = 0.
        """
        q = np.zeros(self.n + 1)
        e = self.support.locate(x_T)
        pf = np.concatenate([self.p_crane, self.support.params(e)])
        u0 = np.zeros(3) if u0 is None else u0
        Kl = self.__dict__.get("_static_lu")
        if Kl is None:  # factored once: a design study measures ~100 static states per simulator
            Kl = self._static_lu = spla.splu(self.nm.K.tocsc()[:self.n, :self.n])
        idx = self.nm.idx[e]
        for _ in range(3):
            s = q[idx]
            _, f_s, _ = self._rhs_fn(xc0, s, np.zeros_like(s), np.zeros_like(s), u0, pf)
            F = self.nm.pad(self.F_ext)
            F[idx] += np.asarray(f_s).ravel()
            q[:self.n] = Kl.solve(F[:self.n])
        return q[:self.n]

    # -- the run --------------------------------------------------------------------------
    def run(self, xc0, t_end, inputs, *, q0=None, v0=None, progress=None, energy=False, structure_load=None):
        """Integrate from t = 0 to ``t_end``.

        Parameters
        ----------
        xc0 : array_like
            Initial crane state ``(c, c_dot)`` in the crane model's order
            (``crane_model.crane_state_names``).
        t_end : float
            End time [s].
        inputs : callable
            ``inputs(t) -> (u0, f_z, f_h)``: drive force [N] or acceleration [m/s^2],
            lateral force [N], hoist force [N]. RK4 samples it at its stage times, taking
            the right limit at the start of a step and the left limit at its end, so
            smooth drives keep the scheme's order and drives that jump on the time grid
            (bang-bang, trapezoidal accelerations) are integrated exactly.
        q0, v0 : ndarray, optional
            Initial frame displacement and velocity on the free DOFs; default: static
            deflection under the crane at rest, zero velocity.
        progress : bool, optional
            Show a progress bar (default: when the run has more than 4000 steps).
        structure_load : callable, optional
            ``structure_load(t) -> (n,)``: a time-varying load on the structure's free DOFs
            [N], added to the constant ``F_ext``.
        energy : bool
            Record the total mechanical energy (frame strain + kinetic, crane kinetic +
            potential) in ``info["energy"]`` [J] (one extra call per step).

        Returns
        -------
        SimulationResult
            States: the crane model's state names; outputs: the states, ``x_T_ddot``,
            ``f_drive``, the ``output_names``, ``contact_fx, contact_fy, contact_fz`` (the
            force of the crane on the structure [N]) and ``energy`` when recorded; input:
            the drive value at each time level (``f_x`` [N] or ``a_x`` [m/s^2]).
            ``info["iterations"]``: coupling passes per step.
        """
        t_end = check_positive("t_end", t_end, unit="s")
        if t_end < self.dt:
            raise GantryError("end time shorter than one step", field="t_end", value=t_end,
                              expected=f">= dt = {self.dt}")
        nst = int(round(t_end / self.dt))
        dt = self.dt
        time = np.arange(nst + 1) * dt
        # inputs at the RK4 stage times (one-sided at the step ends) and at the time levels
        if not callable(inputs):
            raise GantryError("inputs must be a function of time", field="inputs", value=type(inputs).__name__,
                              expected="inputs(t) -> (u0, f_z, f_h)")
        Ustage = stage_inputs(inputs, nst, dt)
        Uin = np.array([inputs(t) for t in time.tolist()], dtype=float)
        if not (np.all(np.isfinite(Ustage)) and np.all(np.isfinite(Uin))):
            raise GantryError("the inputs are not finite", field="inputs", value="non-finite",
                              expected="finite drive values")
        st = self.start(xc0, Uin[0], q0=q0, v0=v0, structure_load=structure_load)
        rec = _CraneRecord(self, st, nst, energy)
        Ust9 = np.ascontiguousarray(Ustage.reshape(nst, 9))
        bar = _progress(progress, nst)
        nat = st.native() if not energy else None
        k = 0
        try:
            if nat is not None:
                # the native loop in chunks; a step it leaves to Python is taken by st.step
                U9b, U1b, _, buf = nat.buffers(min(NATIVE_CHUNK, nst))
                while k < nst:
                    m = min(NATIVE_CHUNK, nst - k)
                    U9b[:m] = Ust9[k:k + m]
                    U1b[:m] = Uin[k + 1:k + 1 + m]
                    done, why = st.advance(m)
                    rec.add_rows(k + 1, buf[:done], st)
                    k += done
                    if why == "check":
                        st.check(k, rec.crane)
                    elif why == "python":
                        k += 1
                        st.step(k, Ust9[k - 1], Uin[k])
                        rec.add(k, st)
                        if not (np.isfinite(st.xc).all() and np.isfinite(st.X[0]).all()):
                            st.check(k, rec.crane)
                    if bar is not None:
                        bar.update(done)
                st.check(k, rec.crane)
            else:
                for k in range(1, nst + 1):
                    st.step(k, Ust9[k - 1], Uin[k])
                    rec.add(k, st)
                    if k % st.check_every == 0 or k == nst:
                        st.check(k, rec.crane)
                        if bar is not None:
                            bar.update(st.check_every)
        except SimulationError as exc:
            if exc.field != "x_T" or "left the top beam" not in str(exc):
                raise
            # the trolley reached the end of the beam: return what was computed, marked
            return rec.run(time, Uin, upto=k, message=str(exc))
        finally:
            if bar is not None:
                bar.close()
        return rec.run(time, Uin)

    def start(self, xc0, u0, *, q0=None, v0=None, structure_load=None):
        """The coupled state at t = 0, ready to step (see :class:`CoupledStepper`).

        Parameters
        ----------
        xc0 : array_like
            Initial crane state in ``crane_model.crane_state_names`` order.
        u0 : array_like
            The three inputs at t = 0 (for the initial acceleration).
        q0, v0 : ndarray, optional
            Frame displacement and velocity on the free DOFs; default the static
            deflection under the crane at rest, zero velocity.
        structure_load : callable, optional
            ``structure_load(t) -> (n,)``, added to ``F_ext`` [N].

        Returns
        -------
        CoupledStepper
        """
        return CoupledStepper(self, xc0, u0, q0=q0, v0=v0, structure_load=structure_load)

    def _energy(self, X, xc, e):
        """Frame strain + kinetic energy plus the crane's kinetic + potential energy [J]."""
        n = self.n
        q, v = X[0, :n], X[1, :n]
        Ef = 0.5 * v @ (self.nm.M @ v) + 0.5 * q @ (self.nm.K @ q) - self.F_ext @ q
        cm = self.crane_model
        nc = cm.n_c
        idx = self.nm.idx[e]
        qq = np.concatenate([X[0, idx], xc[:nc]])
        qd = np.concatenate([X[1, idx], xc[nc:]])
        T, V = cm.energy(qq, qd, np.concatenate([self.p_crane, self.support.params(e)]))
        return float(Ef + float(T) + float(V))

    @staticmethod
    def _check_state(xc, X, names, iphi, k, dt, crane, every):
        """Stop on a non-finite state or a swing near the spherical singularity."""
        if not (np.isfinite(xc).all() and np.isfinite(X[0]).all()):
            bad = np.flatnonzero(~np.isfinite(crane[max(k - every, 0):k + 1]).all(axis=1))
            k0 = max(k - every, 0) + (int(bad[0]) if bad.size else every)
            raise SimulationError("the state became non-finite", field="state",
                                  value=f"at t = {k0 * dt:.4g} s, crane {dict(zip(names, np.round(xc, 6)))}",
                                  expected="finite values (reduce dt?)")
        if iphi is not None and abs(xc[iphi]) >= math.pi / 2:
            raise SimulationError("the run diverged: the out-of-plane swing passed 90 deg, which a continuous "
                                  "motion cannot do (unstable time step or coupling?)", field="phi",
                                  value=f"{math.degrees(xc[iphi]):.4g} deg at t = {k * dt:.4g} s",
                                  expected="|phi| < 85 deg")
        if iphi is not None and abs(xc[iphi]) > math.radians(85.0):
            raise SimulationError("the out-of-plane swing angle approaches the spherical-coordinate singularity",
                                  field="phi", value=f"{math.degrees(xc[iphi]):.2f} deg at t = {k * dt:.4g} s",
                                  expected="|phi| < 85 deg")

    def _scatter_full(self, e, f):
        F = np.zeros(self.n + 1)
        F[self.nm.idx[e]] += f
        return F[:self.n]

    @staticmethod
    def _check_phi(phi, t):
        if abs(phi) > math.radians(85.0):
            raise SimulationError("the out-of-plane swing angle approaches the spherical-coordinate singularity",
                                  field="phi", value=f"{math.degrees(phi):.2f} deg at t = {t:.4g} s",
                                  expected="|phi| < 85 deg")


class CoupledStepper:
    """The state of a coupled run and its one-step update (the loop body of the scheme).

    Built by :meth:`CoupledSimulator.start`. ``step(k, u_stages, u_end)`` advances from
    ``t_(k-1)`` to ``t_k``; ``xc`` (crane state), ``X`` (frame rows ``q, v, a, a_new`` on
    the padded free DOFs) and ``e`` (element under the trolley) hold the new state, and
    ``last`` the step's outputs (``x_T_ddot``, drive force, contact force, passes).

    Parameters
    ----------
    sim : CoupledSimulator
        The simulator.
    xc0 : array_like
        Initial crane state.
    u0 : array_like
        The three inputs at t = 0.
    q0, v0 : ndarray, optional
        Initial frame displacement and velocity (default static deflection, at rest).
    structure_load : callable, optional
        Time-varying load on the free DOFs [N].
    """

    check_every = 50

    def __init__(self, sim, xc0, u0, *, q0=None, v0=None, structure_load=None):
        self.sim = sim
        self.k = 0  # time level of the state
        u0 = np.asarray(u0, dtype=float)
        xc = self._check_crane_state(xc0)
        X, e = self._initial_frame(xc, u0, q0, v0)
        P = self._gather_map()
        self.last = self._initial_acceleration(X, xc, e, u0, structure_load)
        self.X, self.xc, self.e = X, xc, e
        self.structure_load = structure_load
        self._bind_inputs(P)
        self._step_constants()

    def _check_crane_state(self, xc0):
        """Check the initial crane state and index its named entries.

        Sets ``names`` and the indices ``ix`` (``x_T``), ``ixd`` (``x_T_dot``) and ``iphi``
        (``phi``, None for a planar crane).

        Parameters
        ----------
        xc0 : array_like
            Initial crane state, ordered as the crane model's ``crane_state_names``.

        Returns
        -------
        ndarray
            A flat float copy of ``xc0`` (the stepper's own state).

        Raises
        ------
        GantryError
            ``xc0`` of the wrong size or with a non-finite entry.
        SimulationError
            A swing angle ``phi`` at the spherical-coordinate singularity.
        """
        cm = self.sim.crane_model
        xc = np.asarray(xc0, dtype=float).ravel().copy()
        if xc.size != cm.n_xc or not np.all(np.isfinite(xc)):
            raise GantryError("wrong or non-finite crane state", field="xc0", value=xc.size,
                              expected=f"{cm.n_xc} finite values: {', '.join(cm.crane_state_names)}")
        names = cm.crane_state_names
        self.names = names
        self.ix = names.index("x_T")
        self.ixd = names.index("x_T_dot")
        self.iphi = names.index("phi") if "phi" in names else None
        if self.iphi is not None:
            self.sim._check_phi(xc[self.iphi], 0.0)
        return xc

    def _initial_frame(self, xc, u0, q0, v0):
        """The element under the trolley and the frame's displacement and velocity at t = 0.

        Parameters
        ----------
        xc : ndarray
            Initial crane state.
        u0 : ndarray
            The three inputs at t = 0.
        q0, v0 : ndarray or None
            Initial frame displacement and velocity on the free DOFs [m, rad] and
            [m/s, rad/s] (None: the static deflection under the crane at ``xc``; at rest).

        Returns
        -------
        X : ndarray, shape (4, n + 1)
            Rows ``q, v, a, a_new`` on the padded free DOFs, the accelerations still zero.
        e : int
            Element under the trolley.

        Raises
        ------
        SimulationError
            The trolley off the top beam.
        """
        sim = self.sim
        e = sim.support.locate(xc[self.ix], 0.0)
        n = sim.n
        self.n = n
        X = np.zeros((4, n + 1))  # rows q, v, a, a_new; entry n is the dummy slot (always 0)
        X[0, :n] = sim.static_state(xc[self.ix], xc, u0) if q0 is None else np.asarray(q0, float)
        if v0 is not None:
            X[1, :n] = np.asarray(v0, float)
        return X, e

    def _gather_map(self):
        """The constant map ``P`` from gathered element rows to the crane pass inputs.

        Also sets the coupling flags ``iterated`` (more than one pass) and ``fixed``
        (exactly two passes, the corrected coupling).

        Returns
        -------
        ndarray, shape (8, 4)
            ``P`` applied to the gathered rows ``X[:, idx] = (q, v, a, a_new)``.
        """
        sim, nm = self.sim, self.sim.nm
        dt = sim.dt
        a0c, a1c, a2, a3, a4, a5, a6, a7 = nm.a
        beta = nm.beta
        # Gathered element rows X[:, idx] = (q, v, a, a_new) map to the pass inputs by P:
        # (s, sd, sdd_step) at t: sdd_step = a (thesis) or the step's mean acceleration
        # (iterated, exact for beta = 1/4); (s1, sd1, sdd1) Newmark-predicted at t1;
        # (hm, hc) = (a0 q + a2 v + a3 a, a1 q + a4 v + a5 a) at t for the effective load
        self.iterated = sim.coupling != "thesis"
        self.fixed = sim.coupling == "corrected"
        return np.array([[1, 0, 0, 0], [0, 1, 0, 0],
                         [0, 0, 0.5, 0.5] if self.iterated else [0, 0, 1, 0],
                         [1, dt, dt * dt * (0.5 - beta), dt * dt * beta],
                         [0, 1, a6, a7],
                         [0, 0, 0, 1],
                         [a0c, a2, a3, 0],
                         [a1c, a4, a5, 0]], float)

    def _initial_acceleration(self, X, xc, e, u0, structure_load):
        """Fill the frame acceleration at t = 0 (Eq. 61) from the equations of motion.

        Parameters
        ----------
        X : ndarray, shape (4, n + 1)
            Frame rows; row 2 (``a``) is written.
        xc : ndarray
            Initial crane state.
        e : int
            Element under the trolley.
        u0 : ndarray
            The three inputs at t = 0.
        structure_load : callable or None
            Time-varying load on the free DOFs [N], added at t = 0.

        Returns
        -------
        tuple
            The step outputs at t = 0: ``x_T_ddot`` [m/s^2], the drive force [N], the
            contact force (x, y, z) [N] and the passes (1).
        """
        sim, nm, sup = self.sim, self.sim.nm, self.sim.support
        ix, ixd, n = self.ix, self.ixd, self.n
        idx = nm.idx[e]
        G = X[:, idx]
        pf = sup.params(e)
        xcd0, f_s0, drive0 = (np.asarray(o).ravel() for o in
                              sim._rhs_fn(xc, G[0], G[1], G[2], u0, np.concatenate([sim.p_crane, pf])))
        N, dN, ddN = sup.shapes(e, xc[ix])
        m = sim.m_move
        Vm, Vc, Vk = m * N, 2 * m * xc[ixd] * dN, m * (xc[ixd] ** 2 * ddN + xcd0[ixd] * dN)
        F0 = nm.pad(sim.F_ext if structure_load is None
                    else sim.F_ext + np.asarray(structure_load(0.0), dtype=float))
        F0[idx] += f_s0 + N.T @ (Vc @ G[1] + Vk @ G[0])
        X[2, :n] = nm.initial_acceleration(X[0, :n], X[1, :n], F0[:n], e, N.T, Vm, Vc, Vk)
        # step outputs: x_T_ddot, drive force, contact force (x, y, z), passes
        return float(xcd0[ixd]), float(drive0[0]), np.linalg.lstsq(N.T, f_s0, rcond=None)[0], 1

    def _bind_inputs(self, P):
        """Lay out the compiled pass's input vector and fill its constant parts.

        The ``v_*`` attributes and ``G4`` are views into one buffer (the native call's own
        where it has one), so a step writes the pass inputs in place and copies nothing.

        Parameters
        ----------
        P : ndarray, shape (8, 4)
            The gather map of :meth:`_gather_map`.
        """
        sim, nm = self.sim, self.sim.nm
        dt = sim.dt
        a0c, a1c = nm.a[0], nm.a[1]
        fn = sim._pass_fn
        fused = sim._fused_fn if sim.coupling == "corrected" else None
        if fused is not None and hasattr(fused, "share_input") and hasattr(fn, "inbuf"):
            fused.share_input(fn)
        self.fn, self.fused = fn, fused
        vin = getattr(fn, "inbuf", None)
        if vin is None:
            vin = np.zeros(sum(sim._in_sizes))
        self.vin = vin
        cuts = np.cumsum([0] + sim._in_sizes)
        (self.v_xc, v_G4, self.v_y0e, self.v_u0, self.v_u1, self.v_pf0, self.v_pf1, self.v_Ge, v_pc, v_P,
         self.v_t0, self.v_h, v_dt, v_a0, v_a1) = (vin[cuts[i]:cuts[i + 1]] for i in range(15))
        v_pc[:] = sim.p_crane
        v_P[:] = P.ravel(order="F")
        self.v_t0[0], self.v_h[0], v_dt[0], v_a0[0], v_a1[0] = 0.0, dt, dt, a0c, a1c
        self.G4 = v_G4.reshape(sim.support.n_s, 4).T  # column-major (4 x ns) view: G4[r] is row r

    def _step_constants(self):
        """Precompute what every step reuses: output offsets, the constant load and its
        solve, the Newmark history coefficients, the node bounds and the pass count."""
        sim, nm, sup = self.sim, self.sim.nm, self.sim.support
        a0c, a1c, a2, a3, a4, a5 = nm.a[:6]
        self.oc = np.cumsum([0] + sim._out_sizes)
        self.F_base = nm.pad(sim.F_ext)
        self.Hm = np.array([[a0c, a2, a3], [a1c, a4, a5]])
        self.yF = nm.solve_padded(self.F_base) if nm.AS is not None else None
        self.lo = [float(v) for v in sup.x_nodes_lo]
        self.hi = [float(v) for v in sup.x_nodes_hi]
        self.max_it = {"thesis": 1, "corrected": 2}.get(sim.coupling, sim.max_iter)
        self.tol = sim.tol if not self.fixed else -1.0
        self.loaded = -1  # element whose parameters and Woodbury block sit in the input buffer

    def _load_element(self, el):
        sup, nm = self.sim.support, self.sim.nm
        self.v_pf0[:] = sup.params(el)
        self.v_pf1[:] = self.v_pf0
        self.v_Ge[:] = nm.G[el].ravel(order="F")

    def _crane_part(self, idx, y0, e, split):
        """One crane pass over the step on element ``e`` with its node crossing; ``split``
        (tau, stage inputs after tau) splits the crane step at an input switch first."""
        fn, vin, oc, ix = self.fn, self.vin, self.oc, self.ix
        nm, sup = self.sim.nm, self.sim.support
        lo, hi, dt = self.lo, self.hi, self.sim.dt
        X, xc = self.X, self.xc
        if split is not None:
            tau, u_b = split
            u_a = self.v_u0.copy()
            self.v_h[0] = tau
            o = fn(vin)
            if not lo[e] <= o[ix] < hi[e]:
                raise SimulationError("an input switch and a node crossing fall in the same step",
                                      field="dt", value=f"{dt} s at t = {self.k * dt:.6g} s",
                                      expected="a time step that separates them (or the reduced simulator)")
            self.v_xc[:] = o[oc[0]:oc[1]]
            self.v_u0[:] = u_b
            self.v_t0[0], self.v_h[0] = tau, dt - tau
            o = fn(vin)
            self.v_t0[0], self.v_h[0] = 0.0, dt
            self.v_xc[:] = xc
            self.v_u0[:] = u_a
            e1 = e
            if not lo[e] <= o[ix] < hi[e]:
                raise SimulationError("an input switch and a node crossing fall in the same step",
                                      field="dt", value=f"{dt} s at t = {self.k * dt:.6g} s",
                                      expected="a time step that separates them (or the reduced simulator)")
            return o, e1
        o = fn(vin)
        e1 = e
        if not lo[e] <= o[ix] < hi[e]:  # crossed into another element during the step
            e1 = sup.locate(o[ix], self.k * dt)
            idx1 = nm.idx[e1]
            # split the crane step at the node: the FE curvature (u'', in the
            # centrifugal term u'' x_dot^2) jumps there; one step across it
            # would cost an O(dt) error per crossing
            xb = hi[e] if o[ix] >= hi[e] else lo[e]
            ixd = self.ixd

            def advance(tau):
                self.v_h[0] = tau
                oa = fn(vin)
                return float(oa[ix]), float(oa[ixd])

            tau = crossing_time(xb, dt, float(xc[ix]), float(xc[ixd]), float(self.last[0]), advance,
                                hi[e] - lo[e])
            self.v_h[0] = tau
            o = fn(vin)  # first part on element e (only the crane state is used)
            self.v_xc[:] = o[oc[0]:oc[1]]
            self.G4[:] = X[:, idx1]
            self.v_y0e[:] = y0[idx1]
            self._load_element(e1)
            self.v_t0[0], self.v_h[0] = tau, dt - tau
            o = fn(vin)
            # restore the buffer for a further pass, which starts again on e
            self.v_t0[0], self.v_h[0] = 0.0, dt
            self.v_xc[:] = xc
            self._load_element(e)
            self.v_y0e[:] = y0[idx]
        return o, e1

    def step(self, k, u_stages, u_end, split=None):
        """Advance from ``t_(k-1)`` to ``t_k``.

        Parameters
        ----------
        k : int
            Index of the new time level.
        u_stages : array_like
            The three inputs at the RK4 stages (9 values, stage-major).
        u_end : array_like
            The three inputs at ``t_k``.
        split : tuple, optional
            ``(tau, u_stages_after)``: the inputs switch at ``t_(k-1) + tau``; the crane
            step is split there (exact for piecewise-constant inputs).
        """
        sim, nm = self.sim, self.sim.nm
        dt, n = sim.dt, self.n
        X, e = self.X, self.e
        oc, ix = self.oc, self.ix
        a0c = nm.a[0]
        a6, a7 = nm.a[6], nm.a[7]
        self.k = k
        self.v_u0[:] = u_stages  # column-major (3 x 3): stage-major rows
        self.v_u1[:] = u_end
        X[3] = X[2]  # first guess of a_new (the thesis scheme keeps it)
        idx = nm.idx[e]
        if self.loaded != e:
            self._load_element(e)
            self.loaded = e
        self.v_xc[:] = self.xc
        # the constant-matrix part of the effective load and its solution, once a
        # step; each pass adds the moving element through Z_e = A0^{-1} P_e only
        if self.structure_load is not None:
            self.F_base[:n] = sim.F_ext + np.asarray(self.structure_load(k * dt), dtype=float)
        if nm.AS is not None:  # the legacy dense path (the golden trajectories' arithmetic)
            H = self.Hm @ X[:3]
            if self.structure_load is not None:
                self.yF = nm.solve_padded(self.F_base)
            y0 = self.yF + nm.AS @ H.ravel()[:nm.AS.shape[1]]
            hm = H[0]
        else:
            a_ = nm.a
            hm = a_[0] * X[0] + a_[2] * X[1] + a_[3] * X[2]
            H = np.concatenate([hm, a_[1] * X[0] + a_[4] * X[1] + a_[5] * X[2]]) if not nm.undamped else hm
            y0 = nm.solve_padded(self.F_base + nm.S @ H)
        r_a = -hm  # a_new = a0 q1 - (a0 q + a2 v + a3 a)
        self.v_y0e[:] = y0[idx]
        xc_prev = q_prev = None
        done = False
        if self.fused is not None and split is None:
            # both passes in one call; a node crossing falls back to the per-pass path
            self.G4[:] = X[:, idx]
            o = self.fused(self.vin)
            if self.lo[e] <= o[ix] < self.hi[e]:
                xc1 = o[oc[0]:oc[1]].copy()
                q1 = y0 + nm.apply_z(e, o[oc[3]:oc[4]])
                a_1 = a0c * q1 + r_a
                e1, it, done = e, 1, True
        if not done:
            for it in range(self.max_it):
                self.G4[:] = X[:, idx]
                o, e1 = self._crane_part(idx, y0, e, split)
                xc1 = o[oc[0]:oc[1]].copy()
                q1 = y0 + nm.apply_z(e1, o[oc[3]:oc[4]])
                a_1 = a0c * q1 + r_a
                if not self.iterated:
                    break
                if not self.fixed:
                    # converged when neither the crane state nor the frame displacement
                    # moves (accelerations carry a0 ~ 1/dt^2 times the round-off of q)
                    tol = self.tol
                    if xc_prev is not None and np.max(np.abs(xc1 - xc_prev)) <= tol * (1.0 + np.max(np.abs(xc1))) \
                            and np.max(np.abs(q1 - q_prev)) <= tol * (1e-12 + np.max(np.abs(q1))):
                        break
                    xc_prev, q_prev = xc1, q1
                X[3] = a_1
            else:
                if not self.fixed:
                    raise SimulationError("the iterated coupling did not converge", field="coupling",
                                          value=f"{sim.max_iter} iterations at t = {k * dt:.4g} s",
                                          expected="a smaller dt, or coupling='corrected'")
        X[1] += a6 * X[2]
        X[1] += a7 * a_1
        X[0] = q1
        X[2] = a_1
        X[:, n] = 0.0
        self.xc, self.e = xc1, e1
        self.last = (o[oc[1] + self.ixd], o[oc[2]], o[oc[4]:oc[5]], it + 1)

    def native(self):
        """The native step loop of this run (:class:`_NativeLoop`), or None where it does
        not apply (no compiler, the iterated coupling, a time-varying structure load, a
        matrix that needed SuperLU)."""
        nl = getattr(self, "_native", False)
        if nl is not False:
            return nl
        sim, nl = self.sim, None
        lib = _kernel() if sim.compile else None
        if (lib is not None and sim.nm.chol is not None and sim.coupling in ("thesis", "corrected")
                and self.structure_load is None and hasattr(self.fn, "inbuf")):
            try:
                nl = _NativeLoop(self, lib)
            except (OSError, AttributeError, ValueError):
                nl = None
        self._native = nl
        return nl

    def advance(self, m, mode="u", drive=None, j0=0):
        """Up to ``m`` steps in the native loop (see :class:`_NativeLoop`).

        The inputs are read from, and the record rows written to, the loop's buffers
        (``native().buffers(m)``: ``U9 (m, 9)``, ``U1 (m, 3)``, ``C3 (m, 3)``, ``rec``) from row ``j0``.

        Parameters
        ----------
        m : int
            Steps.
        mode : {"u", "c"}
            "u": plant inputs at the RK4 stages (``U9``) and at each step's end (``U1``);
            "c": drive commands at the stages (``C3``), put through ``drive``'s law in C with
            the trolley speed at each step's start.
        drive : Drive, optional
            The drive of mode "c".
        j0 : int
            First buffer row.

        Returns
        -------
        tuple
            ``(steps taken, reason)``: reason None when all ``m`` were taken, ``"python"``
            when the next step is left to :meth:`step` (the trolley leaving the beam), or
            ``"check"`` when the last step taken left a non-finite state or a swing angle
            out of range (:meth:`check` reports it). Record rows hold the crane state,
            ``x_T_ddot``, the drive force, the contact force and the frame outputs.
        """
        nl = self._native
        nl.set_law(drive)
        status = nl.run(m, mode, j0)
        if status == 0:
            done, why = m, None
        elif status > 0:
            done, why = status - 1, "python"
        else:
            done, why = -status, "check"
        self.k += done
        return done, why

    def check(self, k, crane_hist=None):
        """Stop on a non-finite state or a swing near the spherical singularity.

        Parameters
        ----------
        k : int
            Current time level.
        crane_hist : ndarray, optional
            Recorded crane history (locates the first non-finite sample).
        """
        hist = crane_hist if crane_hist is not None else self.xc[None, :]
        self.sim._check_state(self.xc, self.X, self.names, self.iphi, k, self.sim.dt, hist, self.check_every)

    def energy(self):
        """Total mechanical energy of frame and crane now [J]."""
        return self.sim._energy(self.X, self.xc, self.e)


class _NativeLoop:
    """The tables of the native step loop (``gk_run``) of one :class:`CoupledStepper`.

    The C loop does per step what :meth:`CoupledStepper.step` does for the thesis and the
    corrected couplings: the Newmark history terms, the constant part of the effective
    load (a CSR product with ``[M C]``), one banded Cholesky solve, the compiled crane pass
    (both passes fused; a node crossing takes the per-pass path with the split crane step),
    ``q1 = y0 + Z_e c_e`` (or a second solve), the Newmark update and the record row. It
    returns to Python for a step it cannot take (the trolley leaving the beam); the Python
    step then reports it.
    """

    def __init__(self, st, lib):
        self.lib = lib
        self.st = st
        # every object the C side points to (arrays, libraries, argument vectors): the
        # tables hold bare addresses, so these must live as long as the loop
        self._keep = []
        fused = st.sim.coupling == "corrected"
        fm, fp = self._pass_tables(fused)
        self._state_buffers()
        self.P = self._pointer_table(fm, fp)
        self.I, self.D = self._scalar_tables(fused)
        self.width = st.sim.crane_model.n_xc + 5 + self.outd.size
        self._ie, self._iloaded, self._ilaw, self._ik = _I.index("e"), _I.index("loaded"), _I.index("law"), _I.index("k")
        self._passes = 2 if fused else 1
        self._drive = False
        self._cap = 0
        self.buffers(16)
        self._run = lib.gk_run
        self._Pa, self._Ia, self._Da = ctypes.addressof(self.P), self.I.ctypes.data, self.D.ctypes.data

    def _arr(self, a, dtype=float):
        """``a`` as a C-contiguous array of ``dtype``, kept alive with the loop.

        Parameters
        ----------
        a : array_like
            The data.
        dtype : numpy dtype
            Element type the C side reads.

        Returns
        -------
        ndarray
            ``a`` itself when already contiguous and of ``dtype``, else a copy.
        """
        a = np.ascontiguousarray(a, dtype=dtype)
        self._keep.append(a)
        return a

    def _fun_tables(self, fun):
        """Load the compiled crane pass ``fun`` and its call tables for the C loop.

        Parameters
        ----------
        fun : casadi.Function
            A flat crane pass (one input vector, the shared ``vin``; one output vector).

        Returns
        -------
        tuple
            ``(function address, argument vector address, result vector address, integer
            work address, real work address, output array)``.

        Raises
        ------
        OSError
            No compiled library for ``fun`` (no compiler).
        """
        path = _compiled.library(fun, PASS_FLAGS).result()
        if path is None:
            raise OSError("no native pass")
        dl, f, (n_arg, n_res, n_iw, n_w) = _compiled.load_function(path, fun.name())
        self._keep.append(dl)  # unloading the library would leave a dangling function pointer
        out = self._arr(np.zeros(fun.nnz_out(0)))
        argv = (ctypes.c_void_p * n_arg)()
        resv = (ctypes.c_void_p * n_res)()
        argv[0] = self.st.vin.ctypes.data
        resv[0] = out.ctypes.data
        iw, w = self._arr(np.zeros(n_iw, dtype=np.int64), np.int64), self._arr(np.zeros(n_w))
        self._keep.extend([argv, resv])
        return (ctypes.cast(f, ctypes.c_void_p).value, ctypes.addressof(argv), ctypes.addressof(resv),
                iw.ctypes.data, w.ctypes.data, out)

    def _pass_tables(self, fused):
        """Call tables of the step's main pass and of the single pass.

        Parameters
        ----------
        fused : bool
            Corrected coupling: the main call runs both passes fused.

        Returns
        -------
        fm, fp : tuple
            :meth:`_fun_tables` of the main and of the single pass.
        """
        flat, flat2 = self.st.sim._pass_funs
        fm = self._fun_tables(flat2 if fused else flat)
        fp = self._fun_tables(flat)
        self.out_main, self.out_pass = fm[5], fp[5]
        return fm, fp

    def _state_buffers(self):
        """The loop's own work vectors: crane state, ``y0``, ``q1``, ``b``, the history
        terms ``hm, hc`` and the recorded DOFs ``outd``."""
        sim, st = self.st.sim, self.st
        n = sim.nm.n
        arr = self._arr
        self.xc = arr(st.xc)
        self.y0, self.q1, self.b = (arr(np.zeros(n + 1)) for _ in range(3))
        H = arr(np.zeros(2 * (n + 1)))  # (hm; hc): the column space of S = [M C]
        self.hm, self.hc = H[:n + 1], H[n + 1:]
        self.outd = arr(sim.out_dofs, np.int32)

    def _pointer_table(self, fm, fp):
        """The array of addresses ``gk_run`` reads, in the order of ``_P``.

        Parameters
        ----------
        fm, fp : tuple
            :meth:`_fun_tables` of the main and of the single pass.

        Returns
        -------
        ctypes array of c_void_p
            One address per name of ``_P`` (None for an absent ``Z``).

        Raises
        ------
        ValueError
            The stepper's frame rows or base load not C-contiguous (the C loop writes them).
        """
        st = self.st
        nm, sup = st.sim.nm, st.sim.support
        n, ch, S, arr = nm.n, nm.chol, nm.S, self._arr
        x_nodes = getattr(sup, "x_nodes", None)
        ptr = {
            "L": ch.Le, "rp": ch.rp, "first": ch.first, "perm": ch.perm, "work": arr(np.zeros(n + 1)),
            "Sp": arr(S.indptr, np.int32), "Si": arr(S.indices, np.int32), "Sx": arr(S.data),
            "F": st.F_base, "X": st.X, "idx": arr(nm.idx, np.int32),
            "Z": arr(nm.Z) if nm.Z is not None else None,
            "Gs": arr(np.stack([g.ravel(order="F") for g in nm.G])),
            "PF": arr(self._params_table(sup)),
            "lo": arr(sup.x_nodes_lo), "hi": arr(sup.x_nodes_hi),
            "xn": arr(x_nodes if x_nodes is not None else np.zeros(1)), "vin": st.vin,
            "fm": fm[0], "argm": fm[1], "resm": fm[2], "iwm": fm[3], "wm": fm[4], "outm": fm[5],
            "fp": fp[0], "argp": fp[1], "resp": fp[2], "iwp": fp[3], "wp": fp[4], "outp": fp[5],
            "outd": self.outd, "xc": self.xc, "y0": self.y0, "hm": self.hm, "hc": self.hc, "q1": self.q1,
            "b": self.b, "iperm": arr(ch.iperm, np.int64),
        }
        # X and F_base are the stepper's own arrays, shared in place rather than copied
        if not (st.X.flags.c_contiguous and st.F_base.flags.c_contiguous):
            raise ValueError("non-contiguous state")
        P = (ctypes.c_void_p * len(_P))()
        for i, k in enumerate(_P):
            v = ptr[k]
            P[i] = None if v is None else (v if isinstance(v, int) else v.ctypes.data)
        return P

    def _scalar_tables(self, fused):
        """The integer and real parameter tables of ``gk_run``, in the orders of ``_I``, ``_D``.

        Parameters
        ----------
        fused : bool
            Corrected coupling: both passes fused in the main call.

        Returns
        -------
        I : ndarray of int64
            Sizes, input and output offsets, state indices and the stepper's counters.
        D : ndarray of float
            Newmark coefficients, ``dt`` [s] and the beam length [m]; the drive-law slots
            are filled by :meth:`set_law`.
        """
        st = self.st
        sim = st.sim
        nm, sup, cm = sim.nm, sim.support, sim.crane_model
        ch = nm.chol
        x_nodes = getattr(sup, "x_nodes", None)
        cuts = np.cumsum([0] + sim._in_sizes)
        oc = st.oc
        ints = {"n": nm.n, "kd": ch.kd, "s_cols": nm.S.shape[1], "ns": sup.n_s, "nxc": cm.n_xc,
                "ne": sup.n_elements, "npf": sup.params(0).size,
                "nnodes": 0 if x_nodes is None else len(x_nodes),
                "o_xc": cuts[0], "o_G4": cuts[1], "o_y0e": cuts[2], "o_u0": cuts[3], "o_u1": cuts[4],
                "o_pf0": cuts[5], "o_pf1": cuts[6], "o_Ge": cuts[7], "o_t0": cuts[10], "o_h": cuts[11],
                "fused": int(fused), "passes": 2 if fused else 1,
                "oc0": oc[0], "oc1": oc[1], "oc2": oc[2], "oc3": oc[3], "oc4": oc[4], "oc5": oc[5],
                "ix": st.ix, "ixd": st.ixd, "iphi": -1 if st.iphi is None else st.iphi,
                "nout": self.outd.size, "law": 0, "e": st.e, "loaded": -1, "hasz": int(nm.Z is not None),
                "k": st.k, "every": st.check_every}
        I = np.array([int(ints[k]) for k in _I], dtype=np.int64)
        D = np.zeros(len(_D))
        D[:8] = nm.a
        D[_D.index("dt")] = sim.dt
        D[_D.index("length")] = getattr(sup, "length", math.inf)
        return I, D

    @staticmethod
    def _params_table(sup):
        npf = sup.params(0).size
        PF = np.zeros((sup.n_elements, max(npf, 1)))
        for e in range(sup.n_elements):
            PF[e, :npf] = sup.params(e)
        return PF

    def set_law(self, drive):
        """Apply ``drive``'s law to stage commands in C (None: the inputs are plant inputs)."""
        if drive is self._drive:
            return
        self._drive = drive
        if drive is None:
            self.I[self._ilaw] = 0
            return
        self.I[self._ilaw] = {"force": 1, "acceleration": 2}.get(drive.kind, 3)
        D = self.D
        D[_D.index("fmax")] = getattr(drive, "f_max", math.inf)
        D[_D.index("amax")] = getattr(drive, "a_max", math.inf)
        D[_D.index("vmax")] = getattr(drive, "v_max", math.inf)
        D[_D.index("tau")] = getattr(drive, "tau", 0.0)

    def buffers(self, m):
        """Input and record buffers for ``m`` steps: ``(U9 (m, 9), U1 (m, 3), C3 (m, 3), rec)``,
        owned by the loop (their addresses are computed once)."""
        if self._cap < m:
            cap = max(m, 2 * self._cap, 16)
            self._bufs = (np.zeros((cap, 9)), np.zeros((cap, 3)), np.zeros((cap, 3)), np.zeros((cap, self.width)))
            self._addr = tuple(x.ctypes.data for x in self._bufs)
            self._cap = cap
        return self._bufs

    def run(self, m, mode, j0=0):
        """Up to ``m`` steps from row ``j0`` of the loop's buffers; returns the C status.

        ``mode`` "u": plant inputs in ``U9, U1``; "c": drive commands in ``C3``.
        """
        st = self.st
        I = self.I
        if st.xc is not self.xc:  # the Python step made a new array
            self.xc[:] = st.xc
        I[self._ie] = st.e
        I[self._ik] = st.k
        I[self._iloaded] = st.loaded
        self.D[14] = st.last[0]  # x_T_ddot at the start (the crossing rule's prediction)
        a9, a1, a3, ar = self._addr
        if mode == "u":
            u9, u1, c3 = a9 + 72 * j0, a1 + 24 * j0, None
        else:
            u9 = u1 = None
            c3 = a3 + 24 * j0
        status = self._run(self._Pa, self._Ia, self._Da, m, u9, u1, c3, ar + 8 * self.width * j0, self.width)
        st.xc = self.xc  # shared with the C loop until the next Python step (copy what you keep)
        st.e = int(I[self._ie])
        st.loaded = int(I[self._iloaded])
        D = self.D
        st.last = (D.item(14), D.item(15), D[16:19].copy(), self._passes)
        return status


class _CraneRecord:
    """Preallocated histories of a coupled run (internal; :meth:`run` returns the result)."""

    def __init__(self, sim, st, nst, energy):
        self.sim = sim
        names = st.names
        self.col = [_CRANE_NAMES.index(nm_) for nm_ in names]
        self.col_sl = slice(0, 8) if list(self.col) == list(range(8)) else self.col
        self.crane = np.zeros((nst + 1, 8))
        self.xdd = np.zeros(nst + 1)
        self.drv = np.zeros(nst + 1)
        self.outs = np.zeros((nst + 1, len(sim.out_dofs)))
        self.cf = np.zeros((nst + 1, 3))
        self.its = np.ones(nst + 1, dtype=int)
        self.E = np.zeros(nst + 1) if energy else None
        self.names = names
        self.nst = nst
        self.crane[0, self.col] = st.xc
        self.add(0, st)

    def add(self, k, st):
        """Record time level ``k`` from the stepper's state and last step outputs."""
        self.crane[k, self.col_sl] = st.xc
        self.xdd[k], self.drv[k], self.cf[k], self.its[k] = st.last
        self.outs[k] = st.X[0, self.sim.out_dofs]
        if self.E is not None:
            self.E[k] = st.energy()

    def add_rows(self, k0, R, st):
        """Record the native loop's rows ``R`` as time levels ``k0, k0 + 1, ...``."""
        m = R.shape[0]
        if not m:
            return
        nxc = len(self.names)
        sl = slice(k0, k0 + m)
        if isinstance(self.col_sl, slice):
            self.crane[sl, self.col_sl] = R[:, :nxc]
        else:
            for j, c in enumerate(self.col):
                self.crane[sl, c] = R[:, j]
        self.xdd[sl] = R[:, nxc]
        self.drv[sl] = R[:, nxc + 1]
        self.cf[sl] = R[:, nxc + 2:nxc + 5]
        self.its[sl] = st.last[3]
        self.outs[sl] = R[:, nxc + 5:]

    def run(self, time, Uin, upto=None, message=None):
        """The :class:`~gantryctl.result.SimulationResult` of the recorded histories (the
        first ``upto`` levels of a run that stopped early, marked ``info["truncated"]``)."""
        from .result import SimulationResult

        sim = self.sim
        n = len(time) if upto is None else int(upto)
        info = {"coupling": sim.coupling, "dt": sim.dt, "n_steps": n - 1, "n_free": sim.n,
                "crane_state_names": list(self.names), "trolley": sim.trolley, "truncated": upto is not None,
                "iterations": self.its[:n].tolist()}
        if message is not None:
            info["message"] = message
        X = self.crane[:n, self.col]
        cols = [X, self.xdd[:n, None], self.drv[:n, None], self.outs[:n], self.cf[:n]]
        names = (tuple(self.names) + ("x_T_ddot", "f_drive") + tuple(sim.out_names)
                 + ("contact_fx", "contact_fy", "contact_fz"))
        if self.E is not None:
            cols.append(self.E[:n, None])
            names += ("energy",)
        inp = "f_x" if sim.trolley == "force" else "a_x"
        return SimulationResult(time[:n], X.T, np.hstack(cols).T, np.asarray(Uin)[:n, :1].T, self.names, names,
                                (inp,), info)


def _progress(progress, n):
    if progress is None:
        progress = n > 4000
    if not progress:
        return None
    from tqdm.auto import tqdm

    return tqdm(total=n, unit="step", desc="coupled", leave=False)
