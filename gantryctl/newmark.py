"""Newmark-beta integration of ``M q'' + C q' + K q = F`` with a moving element.

Standard Newmark (Bathe, *Finite Element Procedures*, Table 9.3; thesis Sec. 2.4.1 and
4.5 with Table 4.1's constants ``a0..a7``), evaluated at ``t_{n+1}``::

    A_{n+1} = K_{n+1} + a0 M_{n+1} + a1 C_{n+1}
    b_{n+1} = F_{n+1} + M_{n+1} (a0 q + a2 q' + a3 q'') + C_{n+1} (a1 q + a4 q' + a5 q'')
    q_{n+1} = A_{n+1}^{-1} b_{n+1}
    q''_{n+1} = a0 (q_{n+1} - q) - a2 q' - a3 q'';   q'_{n+1} = q' + a6 q'' + a7 q''_{n+1}

The thesis' Eq. 64 drops the damping term of ``b`` and Eq. 17 prints ``dt^3/2`` for
``dt^3/6``; both are corrected here (standard form).

The solver works with the increment ``D = q_{n+1} - q``, which is the same equation with
``A q`` moved to the right-hand side::

    A_{n+1} D = F_{n+1} - K_{n+1} q + M_{n+1} (a2 q' + a3 q'') + C_{n+1} (a4 q' + a5 q'')

It avoids the cancellation between ``a0 M q`` and ``A q_{n+1}`` (``a0 = 1/(beta dt^2)``
is large), so round-off stays relative to the step's change, not to the displacement.

**Time-varying matrices cheaply.** ``M, C, K`` are constant except on the element under
the trolley, where a moving mass adds ``U Vm``, ``U Vc`` and ``U Vk`` with ``U = Ng^T``
(12 x r, r = 3, see :func:`gantryctl.loads.moving_mass_factors`). The effective matrix
changes by ``P_e U B P_e^T`` with ``B = Vk + a0 Vm + a1 Vc``. ``A0 = K + a0 M + a1 C``
is factored **once**; ``Z_e = A0^{-1} P_e`` is precomputed for each element the trolley
may visit; each step then applies the Woodbury identity::

    A^{-1} b = y - Z_e U (I_r + B G_e U)^{-1} B y_e,   y = A0^{-1} b,  G_e = P_e^T Z_e

The r x r capacitance solves do not depend on the state, so for a prescribed trajectory
they are done vectorised over blocks of steps before the time loop, leaving two 12-sized
products per step. ``method="refactor"`` assembles and factors the full effective matrix
every step: the plain reference the low-rank path is tested against.

All state vectors carry one trailing dummy entry that stays zero: restrained DOFs of a
moving element map to it, so gathers and scatters need no masks in the loop.
"""

from __future__ import annotations

import ctypes
import hashlib
import math
import os
import platform
import shutil
import subprocess
import tempfile
import threading
import time
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.sparse.csgraph import reverse_cuthill_mckee

from . import compiled as _compiled
from .errors import GantryError, SimulationError, check_positive


__all__ = [
    "BandedCholesky",
    "MovingNewmark",
    "NewmarkConstants",
    "MovingChunk",
    "NewmarkRun",
    "NewmarkSolver",
    "rayleigh_damping",
]


# ----------------------------------------------------------------------------------------
# native code: banded solves and the Newmark loop of a prescribed moving element
# ----------------------------------------------------------------------------------------
def _isa_flags():
    """``-mavx2 -mfma`` where the CPU has both (x86-64), else nothing.

    The flags name the instruction set rather than ``-march=native``: the cache key holds
    the flags, so a cache shared with an older CPU (which computes flags without them)
    never hands it a library it cannot run. ``-ffp-contract=off`` goes with them
    everywhere: no fused multiply-add contraction, so the arithmetic (and the golden
    trajectories) are those of the plain build.
    """
    if os.environ.get("GANTRYCTL_NO_ISA") or platform.machine().lower() not in ("x86_64", "amd64"):
        return ()
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("flags"):
                    have = set(line.split(":", 1)[1].split())
                    return ("-mavx2", "-mfma") if {"avx2", "fma"} <= have else ()
    except OSError:
        pass
    return ()


#: Compiler flags of the native step loop (``_KERNEL_SOURCE``).
KERNEL_FLAGS = ("-O3", *_isa_flags(), "-ffp-contract=off")

#: First-tier flags of the native libraries in a tiered process
#: (:func:`gantryctl.compiled.tiered`, a fresh ``gantryctl demo``): gcc takes 0.3 s of CPU
#: for the step loop at -O1 against 1.0 s at -O3, and the demo's full-FE runs take ~7 %
#: longer on it (a few ms each), with the same numbers (no contraction, no fast-math). The
#: :data:`KERNEL_FLAGS` library is then compiled by a detached process for the next one.
KERNEL_QUICK_FLAGS = ("-O1", *KERNEL_FLAGS[1:])




#: C source of the banded solves and the case-II Newmark loop; the coupled step loop
#: (:mod:`gantryctl.coupled`) is compiled on top of it.
NEWMARK_C = r"""
/* gantryctl Newmark kernels (see gantryctl/newmark.py, NEWMARK_C). */
#include <math.h>
#include <string.h>

typedef long long ci;

/* the dot of row i of L with w over columns [j0, jend) in four interleaved sums (s0 gets the
   remainder): the arithmetic band_solve uses for every row */
static inline void dot4(const double* restrict Li, const double* restrict w, int j0, int jend, double* s) {
    int j;
    double s0 = 0.0, s1 = 0.0, s2 = 0.0, s3 = 0.0;
    for (j = j0; j + 3 < jend; j += 4) {
        s0 += Li[j] * w[j]; s1 += Li[j + 1] * w[j + 1]; s2 += Li[j + 2] * w[j + 2]; s3 += Li[j + 3] * w[j + 3];
    }
    for (; j < jend; j++) s0 += Li[j] * w[j];
    s[0] = s0; s[1] = s1; s[2] = s2; s[3] = s3;
}

/* solve L L^T x = b in the permuted numbering; b (original numbering, n) -> x (original, n).
   Row i of L is stored from its first nonzero column on: Le[rp[i] + j - first[i]] = L[i][j],
   the diagonal slot holding 1 / L[i][i]; rows of b before `start` are zero.
   Two rows at a time in both sweeps, each with the arithmetic of one row at a time (the same
   products summed in the same order): the solve is a chain of dependent rows, and the second
   row's work that does not wait for the first (its dot up to column i - 1; its updates of the
   columns below) overlaps the first's. */
static void band_solve(int n, const double* restrict Le, const ci* restrict rp, const int* restrict first,
                       const int* restrict perm, double* restrict w, const double* restrict b,
                       double* restrict x, int start) {
    int i, j;
    for (i = 0; i < start; i++) w[i] = 0.0;
    for (i = start; i < n; i++) w[i] = b[perm[i]];
    for (i = start; i < n; i += 2) { /* forward, dot form */
        const double* Li = Le + rp[i] - first[i];   /* Li[j] = L[i][j] */
        int j0 = first[i] > start ? first[i] : start;
        double s[4], t[4];
        if (i + 1 < n) {
            /* row r = i + 1 up to column i - 1; its column-i term goes last into the sum the
               one-row loop puts it in (s3 when it closes a group of four, else s0) */
            const int r = i + 1;
            const double* Lr = Le + rp[r] - first[r];
            int j1 = first[r] > start ? first[r] : start, m = r - j1, last;
            if (m <= 0) {
                t[0] = t[1] = t[2] = t[3] = 0.0;
                last = -1;
            } else if (m % 4 == 0) {
                dot4(Lr, w, j1, i - 3, t);
                t[0] += Lr[i - 3] * w[i - 3]; t[1] += Lr[i - 2] * w[i - 2]; t[2] += Lr[i - 1] * w[i - 1];
                last = 3;
            } else {
                dot4(Lr, w, j1, i, t);
                last = 0;
            }
            dot4(Li, w, j0, i, s);
            w[i] = (w[i] - ((s[0] + s[1]) + (s[2] + s[3]))) * Li[i];
            if (last >= 0) t[last] += Lr[i] * w[i];
            w[r] = (w[r] - ((t[0] + t[1]) + (t[2] + t[3]))) * Lr[r];
        } else {
            dot4(Li, w, j0, i, s);
            w[i] = (w[i] - ((s[0] + s[1]) + (s[2] + s[3]))) * Li[i];
        }
    }
    for (i = n - 1; i >= 1; i -= 2) { /* backward, axpy form: rows i and h = i - 1 */
        const double* Li = Le + rp[i] - first[i];
        const double* Lh = Le + rp[i - 1] - first[i - 1];
        const int fi = first[i], fh = first[i - 1], both = fi > fh ? fi : fh;
        double xi = w[i] * Li[i], xh;
        w[i] = xi;
        if (fi <= i - 1) w[i - 1] -= Li[i - 1] * xi;
        xh = w[i - 1] * Lh[i - 1];
        w[i - 1] = xh;
        /* each column takes row i's update, then row h's */
        for (j = fi; j < fh && j < i - 1; j++) w[j] -= Li[j] * xi;
        for (j = fh; j < fi && j < i - 1; j++) w[j] -= Lh[j] * xh;
        for (j = both; j < i - 1; j++) w[j] = (w[j] - Li[j] * xi) - Lh[j] * xh;
    }
    if (i == 0) w[0] *= Le[rp[0] - first[0]]; /* row 0: the diagonal alone */
    for (i = 0; i < n; i++) x[perm[i]] = w[i];
}

/* b[i] = F[i] + sum_p Sx[p] h[Si[p]] (CSR rows 0..nr-1). Four rows at a time, each summed in
   its own order: the arithmetic of one row at a time, with four independent add chains. */
static void csr_affine(int nr, const int* restrict Sp, const int* restrict Si, const double* restrict Sx,
                       const double* restrict h, const double* restrict F, double* restrict b) {
    int i = 0, p, t;
    for (; i + 3 < nr; i += 4) {
        int p0 = Sp[i], p1 = Sp[i + 1], p2 = Sp[i + 2], p3 = Sp[i + 3], m;
        const int e0 = Sp[i + 1], e1 = Sp[i + 2], e2 = Sp[i + 3], e3 = Sp[i + 4];
        double s0 = 0.0, s1 = 0.0, s2 = 0.0, s3 = 0.0;
        m = e0 - p0;
        if (e1 - p1 < m) m = e1 - p1;
        if (e2 - p2 < m) m = e2 - p2;
        if (e3 - p3 < m) m = e3 - p3;
        for (t = 0; t < m; t++) {
            s0 += Sx[p0 + t] * h[Si[p0 + t]];
            s1 += Sx[p1 + t] * h[Si[p1 + t]];
            s2 += Sx[p2 + t] * h[Si[p2 + t]];
            s3 += Sx[p3 + t] * h[Si[p3 + t]];
        }
        for (p = p0 + m; p < e0; p++) s0 += Sx[p] * h[Si[p]];
        for (p = p1 + m; p < e1; p++) s1 += Sx[p] * h[Si[p]];
        for (p = p2 + m; p < e2; p++) s2 += Sx[p] * h[Si[p]];
        for (p = p3 + m; p < e3; p++) s3 += Sx[p] * h[Si[p]];
        b[i] = F[i] + s0;
        b[i + 1] = F[i + 1] + s1;
        b[i + 2] = F[i + 2] + s2;
        b[i + 3] = F[i + 3] + s3;
    }
    for (; i < nr; i++) {
        double s0 = 0.0;
        for (p = Sp[i]; p < Sp[i + 1]; p++) s0 += Sx[p] * h[Si[p]];
        b[i] = F[i] + s0;
    }
}

/* the Newmark commit of one step: a = a0 q1 - hm, v += a6 a_old + a7 a, q = q1; returns
   sum(q1 * 0) (non-finite if any q1 is) for the step's finiteness check */
static double nm_commit(int n1, const double* restrict q1, const double* restrict hm, double a0, double a6,
                        double a7, double* restrict q, double* restrict v, double* restrict a) {
    double fin = 0.0;
    int i;
    for (i = 0; i < n1; i++) {
        double an_ = a0 * q1[i] - hm[i];
        v[i] += a6 * a[i];
        v[i] += a7 * an_;
        q[i] = q1[i];
        a[i] = an_;
        fin += q1[i] * 0.0;
    }
    return fin;
}

/* q1[i] = y0[i] + sum_j Z[i][j] c[j] (rows 0..nr-1 of a row-major nr x ns block), four rows at
   a time, each row summed in order (the arithmetic of one row at a time) */
static void zc_rows(int nr, int ns, const double* restrict Z, const double* restrict c, const double* restrict y0,
                    double* restrict q1) {
    int i = 0, j;
    for (; i + 3 < nr; i += 4) {
        const double *Z0 = Z + (size_t)i * ns, *Z1 = Z0 + ns, *Z2 = Z1 + ns, *Z3 = Z2 + ns;
        double s0 = 0.0, s1 = 0.0, s2 = 0.0, s3 = 0.0;
        for (j = 0; j < ns; j++) {
            s0 += Z0[j] * c[j];
            s1 += Z1[j] * c[j];
            s2 += Z2[j] * c[j];
            s3 += Z3[j] * c[j];
        }
        q1[i] = y0[i] + s0;
        q1[i + 1] = y0[i + 1] + s1;
        q1[i + 2] = y0[i + 2] + s2;
        q1[i + 3] = y0[i + 3] + s3;
    }
    for (; i < nr; i++) {
        const double* Zr = Z + (size_t)i * ns;
        double s0 = 0.0;
        for (j = 0; j < ns; j++) s0 += Zr[j] * c[j];
        q1[i] = y0[i] + s0;
    }
}

/* selected inverse: Zb[i*(kd+1) + d] = (A^-1)[i][i+d] (permuted numbering) for d <= kd */
int gk_selinv(int n, int kd, const double* L, double* Zb) {
    int i, a, d;
    const int s1 = kd + 1;
    for (i = n - 1; i >= 0; i--) {
        const double Lii = 1.0 / L[(size_t)i * s1 + kd]; /* the diagonal slot holds 1 / L[i][i] */
        int m = kd < n - 1 - i ? kd : n - 1 - i;
        for (d = 1; d <= m; d++) {
            double s = 0.0;
            for (a = 1; a <= m; a++) {
                int k = i + a, j = i + d;
                double Lki = L[(size_t)k * s1 + kd - a];
                double Zkj = k <= j ? Zb[(size_t)k * s1 + (j - k)] : Zb[(size_t)j * s1 + (k - j)];
                s += Lki * Zkj;
            }
            Zb[(size_t)i * s1 + d] = -s / Lii;
        }
        {
            double s = 0.0;
            for (a = 1; a <= m; a++) s += L[(size_t)(i + a) * s1 + kd - a] * Zb[(size_t)i * s1 + a];
            Zb[(size_t)i * s1] = (1.0 / Lii - s) / Lii;
        }
    }
    return 0;
}

/* x = A^{-1} b (original numbering, n) */
int gk_solve(int n, const double* Le, const ci* rp, const int* first, const int* perm, double* work,
             const double* b, double* x) {
    band_solve(n, Le, rp, first, perm, work, b, x, 0);
    return 0;
}

/* Newmark with a prescribed moving element (MovingNewmark.run_schedule; load case II): m steps.
   T: Le rp first perm work Sp Si Sx F X idx Z H y0 b q1 outd iperm states; J: n ns nout hasz;
   D: a0..a7. Step k: element elem[k], load c_k = fk[k] + M3[k] (hm_e; hc_e; y0_e) (M3 NULL: c_k = fk[k]),
   y0 = A0^-1 (F + [M C] (hm; hc)), q1 = y0 + Z_e c_k; out[k] = q1[outd]. Returns 0, or 1 + k when
   the state after step k is not finite (it is kept for the report). */
int gk_newmark(void** T, const ci* J, const double* D, int m, const int* elem, const double* fk, const double* M3,
               double* out) {
    const int n = (int)J[0], ns = (int)J[1], nout = (int)J[2], hasz = (int)J[3], n1 = n + 1;
    const double* Le = (const double*)T[0];
    const ci* rp = (const ci*)T[1];
    const int* first = (const int*)T[2];
    const int* perm = (const int*)T[3];
    double* work = (double*)T[4];
    const int* Sp = (const int*)T[5];
    const int* Si = (const int*)T[6];
    const double* Sx = (const double*)T[7];
    const double* F = (const double*)T[8];
    double* X = (double*)T[9];
    const int* idxs = (const int*)T[10];
    const double* Zs = (const double*)T[11];
    double* hm = (double*)T[12];
    double* hc = hm + n1;
    double* y0 = (double*)T[13];
    double* b = (double*)T[14];
    double* q1 = (double*)T[15];
    const int* outd = (const int*)T[16];
    const ci* ip = (const ci*)T[17];
    double* states = (double*)T[18];
    const double a0 = D[0], a1 = D[1], a2 = D[2], a3 = D[3], a4 = D[4], a5 = D[5], a6 = D[6], a7 = D[7];
    double* q = X;
    double* v = X + n1;
    double* a = X + 2 * (size_t)n1;
    double g[3 * 64], c[64];
    int i, j, k;
    if (ns > 64) return 1;
    for (k = 0; k < m; k++) {
        const int e = elem[k];
        const int* idx = idxs + (size_t)e * ns;
        double fin = 0.0;
        for (i = 0; i < n1; i++) {
            hm[i] = a0 * q[i] + a2 * v[i] + a3 * a[i];
            hc[i] = a1 * q[i] + a4 * v[i] + a5 * a[i];
        }
        csr_affine(n1, Sp, Si, Sx, hm, F, b);
        band_solve(n, Le, rp, first, perm, work, b, y0, 0);
        y0[n] = 0.0;
        if (M3) {
            const double* Mk = M3 + (size_t)k * ns * 3 * ns;
            for (j = 0; j < ns; j++) { g[j] = hm[idx[j]]; g[ns + j] = hc[idx[j]]; g[2 * ns + j] = y0[idx[j]]; }
            for (i = 0; i < ns; i++) {
                const double* Mr = Mk + (size_t)i * 3 * ns;
                double s = 0.0;
                for (j = 0; j < 3 * ns; j++) s += Mr[j] * g[j];
                c[i] = fk[(size_t)k * ns + i] + s;
            }
        } else {
            for (i = 0; i < ns; i++) c[i] = fk[(size_t)k * ns + i];
        }
        if (hasz) {
            zc_rows(n1, ns, Zs + (size_t)e * n1 * ns, c, y0, q1);
        } else {
            int start = n;
            for (i = 0; i < n1; i++) b[i] = 0.0;
            for (j = 0; j < ns; j++) b[idx[j]] += c[j];
            for (j = 0; j < ns; j++) if (idx[j] < n && ip[idx[j]] < start) start = (int)ip[idx[j]];
            if (start >= n) start = 0;
            band_solve(n, Le, rp, first, perm, work, b, q1, start);
            q1[n] = 0.0;
            for (i = 0; i < n1; i++) q1[i] += y0[i];
        }
        fin += nm_commit(n1, q1, hm, a0, a6, a7, q, v, a);
        q[n] = v[n] = a[n] = 0.0;
        for (j = 0; j < nout; j++) out[(size_t)k * nout + j] = q[outd[j]];
        if (states) for (i = 0; i < n; i++) states[(size_t)k * n + i] = q[i];
        if (!isfinite(fin)) return 1 + k;
    }
    return 0;
}

"""

_LIBS = {}
_LIBS_LOCK = threading.Lock()


def _library_path(source, name, flags):
    key = hashlib.sha1("\0".join((source, *flags)).encode()).hexdigest()[:16]
    return _compiled.cache_dir() / f"{name}_{key}.so"


def _build(cc, source, path, flags):
    """Compile ``source`` into ``path`` (None on failure) under a lock file beside it.

    Processes that miss the library at once (the demo's workers, all starting with it) wait
    for the first one's compiler and load its library instead of each running their own.
    """
    with _compiled._FileLock(str(path) + ".lock"):
        if path.exists():
            return path
        tmp = tempfile.mkdtemp(prefix="gantryctl-kernel-")
        try:
            c = os.path.join(tmp, "kernel.c")
            with open(c, "w") as fh:
                fh.write(source)
            out = os.path.join(tmp, path.name)
            t0 = time.perf_counter()
            with open(os.path.join(tmp, "cc.log"), "wb") as log:  # no pipe: see run_compiler
                _compiled.run_compiler([cc, *flags, "-shared", "-fPIC", "-w", "-o", out, c, "-lm"],
                                       log, timeout=300)
            _compiled._log(path.name.rsplit("_", 1)[0], time.perf_counter() - t0)
            os.replace(out, path)
            return path
        except (subprocess.SubprocessError, OSError):
            return None
        finally:
            shutil.rmtree(tmp, ignore_errors=True)


def _upgrade(cc, source, path, flags):
    """Have a detached process compile ``source`` into ``path`` after this one (see
    :func:`gantryctl.compiled.tiered`) unless one is already under way."""
    if _compiled._upgrade_running(path):
        return
    tmp = tempfile.mkdtemp(prefix="gantryctl-kernel-")
    c = os.path.join(tmp, "kernel.c")
    with open(c, "w") as fh:
        fh.write(source)
    if not _compiled._upgrade(cc, c, path, tmp, flags):
        shutil.rmtree(tmp, ignore_errors=True)


def native_library(source, name):
    """Compile C ``source`` once per machine (cached on disk) and load it with ctypes.

    The library goes to :func:`gantryctl.compiled.cache_dir`, keyed by the source and
    :data:`KERNEL_FLAGS`; it is built in a private temporary folder and published by an
    atomic rename. A tiered process (:func:`gantryctl.compiled.tiered`) that misses it
    builds and uses the :data:`KERNEL_QUICK_FLAGS` library instead and leaves the
    :data:`KERNEL_FLAGS` one to a detached compiler.

    Parameters
    ----------
    source : str
        C source.
    name : str
        File-name prefix.

    Returns
    -------
    ctypes.CDLL or None
        None without a C compiler (``GANTRYCTL_NO_COMPILE``) or when compiling failed.
    """
    memo = (name, hashlib.sha1("\0".join((source, *KERNEL_FLAGS)).encode()).hexdigest()[:16])
    with _LIBS_LOCK:
        if memo in _LIBS:
            return _LIBS[memo]
        lib = None
        cc = _compiled._compiler()
        if cc is not None:
            path = _library_path(source, name, KERNEL_FLAGS)
            if not path.exists():
                if _compiled._tiering():
                    quick = _build(cc, source, _library_path(source, name, KERNEL_QUICK_FLAGS), KERNEL_QUICK_FLAGS)
                    if quick is not None:
                        _upgrade(cc, source, path, KERNEL_FLAGS)
                    path = quick
                else:
                    path = _build(cc, source, path, KERNEL_FLAGS)
            if path is not None:
                lib = ctypes.CDLL(str(path))
        _LIBS[memo] = lib
        return lib


def _type_newmark(lib):
    """Declare the :data:`NEWMARK_C` entry points of ``lib``."""
    vp = ctypes.c_void_p
    lib.gk_selinv.restype = ctypes.c_int
    lib.gk_selinv.argtypes = [ctypes.c_int, ctypes.c_int, vp, vp]
    lib.gk_solve.restype = ctypes.c_int
    lib.gk_solve.argtypes = [ctypes.c_int, vp, vp, vp, vp, vp, vp, vp]
    lib.gk_newmark.restype = ctypes.c_int
    lib.gk_newmark.argtypes = [vp, vp, vp, ctypes.c_int, vp, vp, vp, vp]


def _newmark_lib():
    """The compiled :data:`NEWMARK_C` (ctypes), or None without a C compiler."""
    lib = native_library(NEWMARK_C, "gantry_newmark")
    if lib is not None and not hasattr(lib, "_gantry_typed"):
        _type_newmark(lib)
        lib._gantry_typed = True
    return lib


#: The legacy dense path (``solver="auto"``) inverts ``A0`` up to this many free DOFs.
DENSE_MAX = 600

#: Keep ``Z_e = A0^{-1} P_e`` for every support element while they fit in this many bytes
#: (then ``q1 = y0 + Z_e c_e`` costs 12 n flops); beyond, the moving element's share is one
#: more banded solve a step and ``G_e`` comes from the selected inverse (memory O(n)).
Z_MAX_BYTES = 32 * 2**20


@dataclass(frozen=True)
class NewmarkConstants:
    """Newmark parameters and the integration constants of Table 4.1.

    Parameters
    ----------
    dt : float
        Time step [s].
    beta, gamma : float
        Newmark parameters [-]; 1/4 and 1/2 (constant average acceleration,
        unconditionally stable, no numerical damping) by default. Unconditional
        stability needs ``gamma >= 1/2`` and ``beta >= (gamma + 1/2)^2 / 4``.
    """

    dt: float
    beta: float = 0.25
    gamma: float = 0.5

    def __post_init__(self):
        object.__setattr__(self, "dt", check_positive("dt", self.dt, unit="s"))
        object.__setattr__(self, "beta", check_positive("beta", self.beta))
        g = float(self.gamma)
        if not math.isfinite(g) or g < 0:
            raise GantryError("must be finite and >= 0", field="gamma", value=self.gamma, expected=">= 0 (1/2 standard)")
        object.__setattr__(self, "gamma", g)

    @property
    def a(self):
        """The constants ``(a0, ..., a7)`` of Table 4.1 as a tuple."""
        dt, b, g = self.dt, self.beta, self.gamma
        return (1.0 / (b * dt * dt), g / (b * dt), 1.0 / (b * dt), 1.0 / (2.0 * b) - 1.0,
                g / b - 1.0, 0.5 * dt * (g / b - 2.0), dt * (1.0 - g), g * dt)

    @property
    def unconditionally_stable(self):
        """True when the parameters give an unconditionally stable scheme."""
        return self.gamma >= 0.5 and self.beta >= 0.25 * (self.gamma + 0.5) ** 2 - 1e-15


def rayleigh_damping(model, zeta, *, modes=(0, 1)):
    """Rayleigh coefficients from the frame's two lowest modes (Eq. 53-54).

    Parameters
    ----------
    model : FEModel
        The assembled frame (without any moving mass).
    zeta : float
        Damping ratio [-] at both control modes; 0 gives no damping.
    modes : (int, int)
        Indices of the two control modes (0-based, ascending frequency).

    Returns
    -------
    alpha : float
        Mass-proportional coefficient [1/s] (``C = alpha M + beta K``).
    beta : float
        Stiffness-proportional coefficient [s].
    omegas : tuple of float
        The two control circular frequencies [rad/s] (empty when ``zeta == 0``).
    """
    from .fe.assemble import modal_analysis, rayleigh_coefficients

    z = float(zeta)
    if not math.isfinite(z) or not 0.0 <= z < 1.0:
        raise GantryError("damping ratio out of range", field="damping", value=zeta, expected="0 <= zeta < 1")
    if z == 0.0:
        return 0.0, 0.0, ()
    i, j = (int(m) for m in modes)
    md = modal_analysis(model, max(i, j) + 1)
    w1, w2 = float(md.omega[i]), float(md.omega[j])
    a, b = rayleigh_coefficients(w1, w2, z)
    return a, b, (w1, w2)


@dataclass
class MovingChunk:
    """Per-step inputs of the moving element for a block of consecutive time levels.

    Attributes
    ----------
    elem : ndarray of int, shape (n,)
        Index into the solver's moving-element table at each time level.
    f : ndarray, shape (n, 12)
        Element nodal loads in global axes [N, N m] at each time level.
    U : ndarray, shape (n, 12, r), optional
        Left factor of the moving blocks (``Ng^T`` for a moving mass); None for a moving force.
    Vm, Vc, Vk : ndarray, shape (n, r, 12), optional
        Right factors: the element adds ``U Vm`` to M, ``U Vc`` to C and ``U Vk`` to K.
    """

    elem: np.ndarray
    f: np.ndarray
    U: np.ndarray | None = None
    Vm: np.ndarray | None = None
    Vc: np.ndarray | None = None
    Vk: np.ndarray | None = None

    @property
    def n(self):
        """Number of time levels in the chunk."""
        return int(np.shape(self.elem)[0])

    @property
    def has_blocks(self):
        """True when the element changes the matrices (moving mass)."""
        return self.U is not None


@dataclass
class NewmarkRun:
    """Output of :meth:`NewmarkSolver.run`.

    Attributes
    ----------
    out : ndarray, shape (n_steps + 1, n_out)
        Displacements at the requested DOFs at every time level [m, rad].
    q, v, a : ndarray, shape (n_free,)
        Final displacement, velocity and acceleration on the free DOFs.
    states : ndarray, shape (n_steps + 1, n_free), optional
        Every displacement vector, when asked for.
    """

    out: np.ndarray
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    states: np.ndarray | None = None


class BandedCholesky:
    """``A = L L^T`` of a sparse symmetric positive definite matrix, renumbered to a narrow band.

    Reverse Cuthill-McKee renumbering, LAPACK's banded Cholesky (``dpbtrf`` through
    :func:`scipy.linalg.cholesky_banded`), and the factor kept row by row with each row's
    envelope (its first nonzero column), which the native solves skip to: the work per
    solve is ``2 n p`` multiply-adds for the mean profile ``p`` (~30 on the thesis frame),
    linear in the DOFs.

    Parameters
    ----------
    A : sparse matrix, shape (n, n)
        Symmetric positive definite.
    groups : ndarray of int, shape (n_g, m), optional
        Index groups (e.g. the free DOFs of each support element; -1 entries ignored) whose
        every pair must fall inside the band, so that :meth:`inverse_entries` can read
        them (an element's axial and bending DOFs need not be coupled in ``A``).

    Raises
    ------
    numpy.linalg.LinAlgError
        If ``A`` is not positive definite.
    """

    def __init__(self, A, groups=None):
        A = sp.csr_matrix(A, dtype=float)
        n = A.shape[0]
        self.n = n
        G = abs(A)
        if groups is not None and n > 1:
            rr, cc = [], []
            for g in np.asarray(groups, dtype=int):
                g = g[g >= 0]
                rr.append(np.repeat(g, g.size))
                cc.append(np.tile(g, g.size))
            if rr:
                rr, cc = np.concatenate(rr), np.concatenate(cc)
                G = G + sp.csr_matrix((np.ones(rr.size), (rr, cc)), shape=(n, n))
        perm = reverse_cuthill_mckee(G.tocsr(), symmetric_mode=False).astype(np.int64) if n > 1 else np.arange(n)
        self.perm = np.ascontiguousarray(perm, dtype=np.int32)
        self.iperm = np.empty(n, dtype=np.int64)
        self.iperm[perm] = np.arange(n)
        B = A[perm][:, perm].tocoo()
        low = B.row >= B.col
        r, c, v = B.row[low], B.col[low], B.data[low]
        Gp = G.tocsr()[perm][:, perm].tocoo()
        kd = int(np.max(np.abs(Gp.row - Gp.col))) if Gp.nnz else 0
        self.kd = kd
        ab = np.zeros((kd + 1, n))
        ab[r - c, c] = v
        self.cb = sla.cholesky_banded(ab, lower=True)
        # row layout: Lr[i, kd - (i - j)] = L[i, j]
        Lr = np.zeros((n, kd + 1))
        for d in range(kd + 1):
            Lr[d:, kd - d] = self.cb[d, :n - d]
        Lr[:, kd] = 1.0 / Lr[:, kd]  # the native solves multiply by the reciprocal diagonal
        self.L = np.ascontiguousarray(Lr)
        first = np.arange(n)
        np.minimum.at(first, r, c)
        self.first = np.ascontiguousarray(first, dtype=np.int32)
        self._work = np.zeros(max(n, 1))
        # the envelope rows (first nonzero column .. diagonal), contiguous, for the solves
        cnt = np.arange(n) - first + 1
        self.rp = np.zeros(n + 1, dtype=np.int64)
        np.cumsum(cnt, out=self.rp[1:])
        cols = np.concatenate([np.arange(f, i + 1) for i, f in enumerate(first.tolist())]) if n else np.zeros(0, int)
        rows = np.repeat(np.arange(n), cnt)
        self.Le = np.ascontiguousarray(Lr[rows, kd - (rows - cols)])

    def solve(self, b):
        """``A^{-1} b`` for a vector or the columns of a matrix (original numbering)."""
        b = np.asarray(b, dtype=float)
        lib = _newmark_lib()
        if b.ndim == 1 and lib is not None:  # the native loop's own solve (same round-off)
            b = np.ascontiguousarray(b)
            x = np.empty(self.n)
            lib.gk_solve(self.n, self.Le.ctypes.data, self.rp.ctypes.data, self.first.ctypes.data, self.perm.ctypes.data,
                         self._work.ctypes.data, b.ctypes.data, x.ctypes.data)
            return x
        x = sla.cho_solve_banded((self.cb, True), b[self.perm], check_finite=False)
        out = np.empty_like(x)
        out[self.perm] = x
        return out

    def inverse_band(self):
        """The selected inverse: ``Zb[i, d] = (A^{-1})[i, i + d]`` in the renumbering, d <= kd.

        Every entry of ``A^{-1}`` inside the band, by the Takahashi recurrence on the
        factor (``n kd^2`` operations; native when a compiler is available).
        """
        n, kd = self.n, self.kd
        Zb = np.zeros((n, kd + 1))
        lib = _newmark_lib()
        if lib is not None:
            lib.gk_selinv(n, kd, self.L.ctypes.data, Zb.ctypes.data)
            return Zb
        L = self.L
        for i in range(n - 1, -1, -1):
            m = min(kd, n - 1 - i)
            Lii = 1.0 / L[i, kd]
            if m:
                Lc = np.array([L[i + a, kd - a] for a in range(1, m + 1)])
                W = np.empty((m, m))
                for a in range(m):
                    for d in range(m):
                        k, j = i + 1 + a, i + 1 + d
                        W[a, d] = Zb[k, j - k] if k <= j else Zb[j, k - j]
                Zb[i, 1:m + 1] = -(Lc @ W) / Lii
                Zb[i, 0] = (1.0 / Lii - Lc @ Zb[i, 1:m + 1]) / Lii
            else:
                Zb[i, 0] = 1.0 / Lii**2
        return Zb

    def inverse_entries(self, rows, cols, Zb=None):
        """Entries ``(A^{-1})[rows, cols]`` (original numbering) inside the band.

        Parameters
        ----------
        rows, cols : ndarray of int
            Index pairs (broadcast); every pair must lie within the renumbered band.
        Zb : ndarray, optional
            :meth:`inverse_band`, if already computed.
        """
        Zb = self.inverse_band() if Zb is None else Zb
        i, j = self.iperm[np.asarray(rows)], self.iperm[np.asarray(cols)]
        lo, hi = np.minimum(i, j), np.maximum(i, j)
        if np.any(hi - lo > self.kd):
            raise ValueError("entry outside the band")
        return Zb[lo, hi - lo]



class MovingNewmark:
    """Newmark-beta for ``(M + U Vm) q'' + (C + U Vc) q' + (K + U Vk) q = F``.

    ``U Vm`` etc. act on the DOFs of one support element at a time (``U = N^T``,
    12 x 3). ``A0 = K + a0 M + a1 C`` is factored once; ``Z_e = A0^{-1} P_e`` is kept
    for every element, and each step applies the Woodbury identity.

    Parameters
    ----------
    M, C, K : sparse matrix, shape (n, n)
        Constant mass [kg], damping [N s/m], stiffness [N/m] on the free DOFs.
    dt : float
        Time step [s].
    dof_table : ndarray of int, shape (n_e, n_s)
        Free DOF of each support coordinate of each element (-1 restrained).
    beta, gamma : float
        Newmark parameters (1/4, 1/2: constant average acceleration).
    solver : {"auto", "banded", "dense", "splu"}
        ``"banded"``: the banded Cholesky factor (:class:`BandedCholesky`) for every mesh
        size, as the native step loops need it (SuperLU if ``A0`` is not positive
        definite). ``"splu"``: SuperLU. ``"dense"``: the explicit inverse of ``A0``
        (SuperLU above :data:`DENSE_MAX` DOFs) and the NumPy loop, bit for bit the
        arithmetic the golden trajectories were recorded with. ``"auto"``: dense up to
        :data:`DENSE_MAX` free DOFs, banded above.
    z_max_bytes : int, optional
        Keep ``Z_e`` for every element up to this many bytes (default :data:`Z_MAX_BYTES`).
    """

    def __init__(self, M, C, K, dt, dof_table, beta=0.25, gamma=0.5, solver="auto", z_max_bytes=None):
        dt = check_positive("dt", dt, unit="s")
        self.M, self.C, self.K = (sp.csr_matrix(X, dtype=float) for X in (M, C, K))
        n = self.K.shape[0]
        self.n = n
        b, g = float(beta), float(gamma)
        self.beta, self.gamma = b, g
        self.a = (1 / (b * dt * dt), g / (b * dt), 1 / (b * dt), 1 / (2 * b) - 1, g / b - 1,
                  0.5 * dt * (g / b - 2), dt * (1 - g), g * dt)
        a0, a1 = self.a[:2]
        A0 = (self.K + a0 * self.M + a1 * self.C).tocsr()
        tab = np.asarray(dof_table, dtype=int)
        self.idx = np.where(tab >= 0, tab, n)  # padded: restrained -> dummy slot n
        self.mask = (tab >= 0).astype(float)
        if solver not in ("auto", "banded", "dense", "splu"):
            raise GantryError("unknown solver", field="solver", value=solver, expected="auto, banded, dense or splu")
        dense = solver == "dense" or (solver == "auto" and n <= DENSE_MAX)
        self.chol = self._Ainv = None
        if dense and n <= DENSE_MAX:
            self._Ainv = np.linalg.inv(A0.toarray())
            solve = self._Ainv.__matmul__
        else:
            try:  # one banded Cholesky factor for every mesh size (SuperLU if A0 is not SPD)
                if dense or solver == "splu":
                    raise np.linalg.LinAlgError
                self.chol = BandedCholesky(A0, groups=tab)
                solve = self.chol.solve
            except np.linalg.LinAlgError:
                self._lu = spla.splu(A0.tocsc())
                solve = self._lu.solve
        self._solve = solve
        n_e, n_s = tab.shape
        zmax = Z_MAX_BYTES if z_max_bytes is None else z_max_bytes
        store_z = self.chol is None or n_e * (n + 1) * n_s * 8 <= zmax or _newmark_lib() is None
        if store_z:
            cols = np.zeros((n, n_e * n_s))
            for e in range(n_e):
                for j in range(n_s):
                    if tab[e, j] >= 0:
                        cols[tab[e, j], e * n_s + j] = 1.0
            Zs = solve(cols).reshape(n, n_e, n_s)
            Z = np.zeros((n_e, n + 1, n_s))
            Z[:, :n] = Zs.transpose(1, 0, 2)
            self.Z = Z
            self.G = np.stack([Z[e][self.idx[e]] * self.mask[e][:, None] for e in range(n_e)])
        else:
            # no n x 12 block per element: G_e from the factor's selected inverse
            self.Z = None
            Zb = self.chol.inverse_band()
            G = np.zeros((n_e, n_s, n_s))
            for e in range(n_e):
                ok = np.flatnonzero(tab[e] >= 0)
                r = tab[e][ok]
                G[e][np.ix_(ok, ok)] = self.chol.inverse_entries(r[:, None], r[None, :], Zb)
            self.G = G
        # padded operators for the coupled loop: vectors carry a dummy slot n (always 0)
        # that restrained support DOFs map to, so gathers and scatters need no masks
        pad = lambda X: sp.csr_matrix((X.tocoo().data, (X.tocoo().row, X.tocoo().col)), shape=(n + 1, n + 1))
        # [M C] acting on the stacked (hm, hc); just M when there is no damping
        self.undamped = self.C.nnz == 0 or not np.any(self.C.data)
        self.S = pad(self.M) if self.undamped else sp.hstack([pad(self.M), pad(self.C)]).tocsr()
        self.S.sort_indices()
        self.AS = None
        if self._Ainv is not None:
            # the legacy dense path: A0^{-1} [M C] once, the effective load's constant part
            # is one dense matvec per step
            Ap = np.zeros((n + 1, n + 1))
            Ap[:n, :n] = self._Ainv
            self._Ap = Ap
            self.AS = np.ascontiguousarray((self.S.T @ Ap.T).T)

    def solve_padded(self, b):
        """``A0^{-1} b`` on a padded vector (n + 1; the dummy slot of the result is 0)."""
        if self.AS is not None:
            return self._Ap @ b
        y = np.zeros(self.n + 1)
        y[:self.n] = self._solve(b[:self.n])
        return y

    def apply_z(self, e, c):
        """``Z_e c = A0^{-1} P_e c`` (padded, n + 1) for element ``e``'s support load ``c``."""
        if self.Z is not None:
            return self.Z[e] @ c
        b = np.zeros(self.n + 1)
        np.add.at(b, self.idx[e], c)
        return self.solve_padded(b)

    def pad(self, v):
        """``v`` (n,) with the dummy slot appended (a new array)."""
        out = np.zeros(self.n + 1)
        out[:self.n] = v
        return out

    def gather(self, v, e):
        """Values of ``v`` (n,) at element ``e``'s support coordinates (0 at restrained)."""
        return np.append(v, 0.0)[self.idx[e]]

    def initial_acceleration(self, q, v, F, e, U, Vm, Vc, Vk):
        """``q''_0`` from the equation of motion at t = 0 (thesis Eq. 61)."""
        r = F - self.C @ v - self.K @ q
        P = self._embed(e)
        Mt = self.M + P @ sp.csr_matrix((U * self.mask[e][:, None]) @ Vm) @ P.T
        r -= P @ ((U * self.mask[e][:, None]) @ (Vc @ self.gather(v, e) + Vk @ self.gather(q, e)))
        return spla.spsolve(Mt.tocsc(), r)

    def _embed(self, e):
        rows = self.idx[e]
        keep = rows < self.n
        return sp.csr_matrix((np.ones(int(keep.sum())), (rows[keep], np.flatnonzero(keep))),
                             shape=(self.n, self.idx.shape[1]))

    def step(self, q, v, a, F, e, U, Vm, Vc, Vk):
        """One step: returns ``(q, v, a)`` at t + dt.

        Parameters
        ----------
        q, v, a : ndarray, shape (n,)
            State at t [m, m/s, m/s^2].
        F : ndarray, shape (n,)
            Load at t + dt [N].
        e : int
            Support element at t + dt.
        U : ndarray, shape (n_s, r)
            Left factor of the moving blocks.
        Vm, Vc, Vk : ndarray, shape (r, n_s)
            Right factors: the element adds ``U Vm`` to M, ``U Vc`` to C, ``U Vk`` to K.
        """
        a0, a1, a2, a3, a4, a5, a6, a7 = self.a
        hm = a0 * q + a2 * v + a3 * a
        hc = a1 * q + a4 * v + a5 * a
        b = F + self.M @ hm + self.C @ hc
        idx, msk = self.idx[e], self.mask[e]
        Um = U * msk[:, None]
        bb = np.zeros(self.n + 1)
        bb[:self.n] = b
        np.add.at(bb, idx, Um @ (Vm @ np.append(hm, 0.0)[idx] + Vc @ np.append(hc, 0.0)[idx]))
        y = self._solve(bb[:self.n])
        B = Vk + a0 * Vm + a1 * Vc
        ye = np.append(y, 0.0)[idx]
        Ge = self.G[e]
        cap = np.eye(B.shape[0]) + B @ (Ge @ Um)
        corr = self.apply_z(e, Um @ np.linalg.solve(cap, B @ ye))[:self.n]
        q1 = y - corr
        a1_ = a0 * (q1 - q) - a2 * v - a3 * a
        v1 = v + a6 * a + a7 * a1_
        return q1, v1, a1_



    # -- a prescribed moving element (load case II) ----------------------------------------
    def prepare(self, elem, f, U=None, Vm=None, Vc=None, Vk=None):
        """Per-step operators of a prescribed moving element, vectorised over the steps.

        With ``g = f + U Vm hm_e + U Vc hc_e`` (the element's load and its share of the
        effective load), ``S = I + B G_e U``, ``W = U S^-1 B`` and ``T = I - W G_e``, the
        Woodbury solution is ``q1 = y0 + Z_e c`` with
        ``c = T g - W y0_e = fk + M3 (hm_e; hc_e; y0_e)``.

        Parameters
        ----------
        elem : ndarray of int, shape (m,)
            Support element of each step (at its end).
        f : ndarray, shape (m, n_s)
            Element loads [N, N m].
        U : ndarray, shape (m, n_s, r), optional
            Left factors of the moving blocks (None: a moving force).
        Vm, Vc, Vk : ndarray, shape (m, r, n_s), optional
            Right factors: the element adds ``U Vm`` to M, ``U Vc`` to C, ``U Vk`` to K.

        Returns
        -------
        elem : ndarray of int32, shape (m,)
        fk : ndarray, shape (m, n_s)
        M3 : ndarray, shape (m, n_s, 3 n_s) or None

        Raises
        ------
        SimulationError
            If a step's capacitance matrix is singular.
        """
        elem = np.ascontiguousarray(elem, dtype=np.int32)
        mask = self.mask[elem]
        f = np.asarray(f, dtype=float) * mask
        if U is None:
            return elem, np.ascontiguousarray(f), None
        a0, a1 = self.a[:2]
        U = np.asarray(U, dtype=float) * mask[:, :, None]
        Vm, Vc, Vk = (np.asarray(V, dtype=float) * mask[:, None, :] for V in (Vm, Vc, Vk))
        B = Vk + a0 * Vm + a1 * Vc
        G = self.G[elem]
        Scap = (B @ G) @ U
        r = U.shape[-1]
        Scap[:, np.arange(r), np.arange(r)] += 1.0
        try:
            Sinv = np.linalg.inv(Scap)
        except np.linalg.LinAlgError:
            raise SimulationError("the moving-element update makes the effective matrix singular",
                                  field="moving mass", expected="a mass and speed the frame can carry") from None
        W = (U @ Sinv) @ B
        T = -(W @ G)
        ns = T.shape[-1]
        T[:, np.arange(ns), np.arange(ns)] += 1.0
        fk = (T @ f[:, :, None])[:, :, 0]
        M3 = np.concatenate([T @ (U @ Vm), T @ (U @ Vc), -W], axis=2)
        return elem, np.ascontiguousarray(fk), np.ascontiguousarray(M3)

    def _native_tables(self):
        """The constant tables of ``gk_newmark`` (None without the compiled kernel)."""
        nt = getattr(self, "_nt", False)
        if nt is not False:
            return nt
        lib = _newmark_lib() if self.chol is not None else None
        nt = None
        if lib is not None:
            ch, n = self.chol, self.n
            keep = dict(work=np.zeros(n + 1), Sp=np.ascontiguousarray(self.S.indptr, dtype=np.int32),
                        Si=np.ascontiguousarray(self.S.indices, dtype=np.int32), Sx=np.ascontiguousarray(self.S.data),
                        idx=np.ascontiguousarray(self.idx, dtype=np.int32),
                        Z=None if self.Z is None else np.ascontiguousarray(self.Z),
                        H=np.zeros(2 * (n + 1)), y0=np.zeros(n + 1), b=np.zeros(n + 1), q1=np.zeros(n + 1),
                        iperm=np.ascontiguousarray(ch.iperm, dtype=np.int64))
            T = (ctypes.c_void_p * 19)()
            for i, v in enumerate((ch.Le, ch.rp, ch.first, ch.perm, keep["work"], keep["Sp"], keep["Si"], keep["Sx"],
                                   None, None, keep["idx"], keep["Z"], keep["H"], keep["y0"], keep["b"], keep["q1"],
                                   None, keep["iperm"], None)):
                T[i] = None if v is None else v.ctypes.data
            D = np.array(self.a, dtype=float)
            nt = (lib, T, D, keep)
        self._nt = nt
        return nt

    def run_schedule(self, X, elem, fk, M3, F, out_idx, out, states=None):
        """Advance ``X`` over the steps of a prescribed moving element (see :meth:`prepare`).

        Native (``gk_newmark``) with the banded factor and a C compiler, else the same
        arithmetic in NumPy.

        Parameters
        ----------
        X : ndarray, shape (3, n + 1)
            Rows q, v, a on the padded free DOFs (updated in place) [m, m/s, m/s^2].
        elem, fk, M3 : ndarray
            From :meth:`prepare` (m steps).
        F : ndarray, shape (n + 1,)
            Constant load, padded [N].
        out_idx : ndarray of int, shape (n_out,)
            Padded DOF of each recorded output (n: zero).
        out : ndarray, shape (m, n_out)
            Filled with ``q[out_idx]`` after each step.
        states : ndarray, shape (m, n), optional
            Filled with every displacement vector.

        Returns
        -------
        int
            0, or ``1 + k`` when the state after step ``k`` is not finite (``X`` holds it).
        """
        m = int(elem.size)
        nt = self._native_tables()
        if nt is not None and X.flags.c_contiguous and out.flags.c_contiguous and \
                (states is None or states.flags.c_contiguous):
            lib, T, D, keep = nt
            outd = np.ascontiguousarray(out_idx, dtype=np.int32)
            F = np.ascontiguousarray(F, dtype=float)
            T[8], T[9], T[16] = F.ctypes.data, X.ctypes.data, outd.ctypes.data
            T[18] = None if states is None else states.ctypes.data
            J = np.array([self.n, self.idx.shape[1], outd.size, int(self.Z is not None)], dtype=np.int64)
            return lib.gk_newmark(ctypes.addressof(T), J.ctypes.data, D.ctypes.data, m, elem.ctypes.data,
                                  fk.ctypes.data, None if M3 is None else M3.ctypes.data, out.ctypes.data)
        a0, a1, a2, a3, a4, a5, a6, a7 = self.a
        n = self.n
        q, v, a = X
        for k in range(m):
            e = int(elem[k])
            idx = self.idx[e]
            hm = a0 * q + a2 * v + a3 * a
            hc = a1 * q + a4 * v + a5 * a
            H = hm if self.undamped else np.concatenate([hm, hc])
            y0 = self.solve_padded(F + self.S @ H)
            y0[n] = 0.0
            c = fk[k] if M3 is None else fk[k] + M3[k] @ np.concatenate([hm[idx], hc[idx], y0[idx]])
            q1 = y0 + self.apply_z(e, c)
            an = a0 * q1 - hm
            v += a6 * a
            v += a7 * an
            q[:] = q1
            a[:] = an
            X[:, n] = 0.0
            out[k] = q[out_idx]
            if states is not None:
                states[k] = q[:n]
            if not math.isfinite(float(np.sum(q1 * 0.0))):
                return 1 + k
        return 0


def _pad(A, n1):
    """Sparse ``A`` (n x m) in the top-left corner of an n1 x m1 zero matrix (csr)."""
    A = sp.coo_matrix(A)
    return sp.csr_matrix((A.data, (A.row, A.col)), shape=(n1, n1))


class NewmarkSolver:
    """Newmark-beta on the free DOFs under a prescribed moving element (load case II).

    A thin front of :class:`MovingNewmark`, the one Newmark with the Woodbury update that
    the coupled crane uses too: the constant effective matrix is factored once (banded
    Cholesky after a reverse Cuthill-McKee renumbering, inside the factor), the moving
    element enters by the Woodbury identity and, with a C compiler, the whole step loop
    runs natively (``gk_newmark``). All inputs and outputs use the caller's numbering.

    Parameters
    ----------
    M, C, K : sparse matrix, shape (n, n)
        Constant mass [kg], damping [N s/m] and stiffness [N/m] on the free DOFs.
    constants : NewmarkConstants
        Time step and Newmark parameters.
    moving_dofs : array_like of int, shape (n_el, 12)
        Free-DOF index of each DOF of each element the moving load may visit (-1 where
        the DOF is restrained), in element DOF order.
    solver : {"auto", "banded", "dense", "splu"}
        How the constant effective matrix ``A0 = K + a0 M + a1 C`` is factored: banded
        Cholesky (:class:`BandedCholesky`; needs a symmetric positive definite ``A0``;
        the native loop), an explicit dense inverse (up to :data:`DENSE_MAX` DOFs), or
        a sparse LU (SuperLU). ``"auto"`` takes the banded Cholesky when ``A0`` is
        symmetric positive definite, SuperLU otherwise.
    dof_names : sequence of str, optional
        Names of the free DOFs, for error messages ("node 12 uy").
    """

    def __init__(self, M, C, K, constants: NewmarkConstants, moving_dofs, *, solver="auto", dof_names=None):
        if not isinstance(constants, NewmarkConstants):
            raise GantryError("need NewmarkConstants", field="constants", value=type(constants).__name__,
                              expected="NewmarkConstants(dt, beta, gamma)")
        M, C, K = (sp.csr_matrix(X, dtype=float) for X in (M, C, K))
        n = K.shape[0]
        for name, X in (("M", M), ("C", C), ("K", K)):
            if X.shape != (n, n):
                raise GantryError("matrices must be square and of one size", field=name, value=X.shape,
                                  expected=f"({n}, {n})")
            if not np.all(np.isfinite(X.data)):
                raise GantryError("matrix contains non-finite entries", field=name, value="non-finite",
                                  expected="finite numbers")
        md = np.asarray(moving_dofs, dtype=int)
        if md.ndim != 2 or md.shape[1] != 12 or md.min(initial=0) < -1 or md.max(initial=0) >= n:
            raise GantryError("moving-element DOF table must be (n_el, 12) free indices or -1",
                              field="moving_dofs", value=md.shape, expected=f"(n_el, 12) in -1..{n - 1}")
        if solver not in ("auto", "banded", "dense", "splu"):
            raise GantryError("unknown linear solver", field="solver", value=solver,
                              expected="auto, banded, dense or splu")
        self.constants = constants
        self.n = n
        self.M, self.C, self.K = M, C, K
        a0, a1 = constants.a[:2]
        A = (K + a0 * M + a1 * C).tocsr()
        self.A = A.tocsc()
        self.dof_names = list(dof_names) if dof_names is not None else None
        kind = solver
        if solver in ("auto", "banded"):
            scale = float(np.abs(A.data).max(initial=0.0))
            sym = abs(A - A.T).max() <= 1e-13 * scale if n else True
            if not sym:
                if solver == "banded":
                    raise GantryError("banded Cholesky needs a symmetric effective matrix", field="solver",
                                      value="banded", expected="symmetric M, C, K, or solver='splu'")
                kind = "splu"
            else:
                kind = "banded"
        try:
            self.nm = MovingNewmark(M, C, K, constants.dt, md, constants.beta, constants.gamma, solver=kind)
        except (np.linalg.LinAlgError, RuntimeError) as exc:
            raise SimulationError(f"the effective stiffness K + a0 M + a1 C cannot be factored ({exc})",
                                  field="frame", expected="a supported frame (see gantryctl modal)") from None
        nm = self.nm
        if nm.chol is not None:
            self.solver = "banded"
        elif nm._Ainv is not None:
            self.solver = "dense"
        else:
            self.solver = "splu"
            if solver == "banded":
                raise SimulationError("the effective matrix K + a0 M + a1 C is not positive definite",
                                      field="solver", value="banded", expected="a supported frame, or solver='splu'")
        if not np.all(np.isfinite(nm.G)):
            raise SimulationError("the effective stiffness K + a0 M + a1 C is singular", field="frame",
                                  expected="a supported frame (see gantryctl modal)")
        # the factor's renumbering (informational: states stay in the caller's numbering)
        self.perm = nm.chol.perm.astype(int) if nm.chol is not None else np.arange(n)
        self.iperm = np.empty(n, dtype=int)
        self.iperm[self.perm] = np.arange(n)
        n1 = n + 1
        self.gidx = nm.idx
        self.emask = md >= 0
        self.Z, self.G = nm.Z, nm.G
        # the refactor reference works in the increment form with [M C -K]
        S = sp.hstack([_pad(M, n1), _pad(C, n1), -_pad(K, n1)]).tocsr()
        S.sort_indices()
        self._S = S

    def to_internal(self, x):
        """A free-DOF vector (or (..., n) array) in the factor's renumbering."""
        return np.asarray(x)[..., self.perm]

    def to_external(self, x):
        """Back from the factor's renumbering to the caller's."""
        return np.asarray(x)[..., self.iperm]

    # ----------------------------------------------------------------------------------
    def _check_chunk(self, ch: MovingChunk):
        elem = np.asarray(ch.elem, dtype=int)
        if elem.min(initial=0) < 0 or elem.max(initial=0) >= self.gidx.shape[0]:
            raise GantryError("moving element index out of range", field="elem", value=int(elem.max()),
                              expected=f"0..{self.gidx.shape[0] - 1}")
        return elem

    def _blocks_full(self, ch: MovingChunk, j, which):
        """Element blocks (12x12) of chunk row j: 'M', 'C', 'K' or 'A' (effective)."""
        m = self.emask[int(ch.elem[j])]
        U = ch.U[j] * m[:, None]
        V = {"M": ch.Vm[j], "C": ch.Vc[j], "K": ch.Vk[j]}
        if which == "A":
            a0, a1 = self.constants.a[:2]
            Vx = ch.Vk[j] + a0 * ch.Vm[j] + a1 * ch.Vc[j]
        else:
            Vx = V[which]
        return U @ (Vx * m[None, :])

    def _scatter(self, blk, e):
        """12x12 block at the free DOFs of moving element e as a sparse (n, n) matrix."""
        g = self.gidx[e]
        keep = self.emask[e]
        rows = np.repeat(g[keep], keep.sum())
        cols = np.tile(g[keep], keep.sum())
        return sp.csr_matrix((blk[np.ix_(keep, keep)].ravel(), (rows, cols)), shape=(self.n, self.n))

    # ----------------------------------------------------------------------------------
    def initial_acceleration(self, ch0: MovingChunk, q0, v0, F_const=None):
        """Acceleration from equilibrium at t0 (Eq. 61) with the moving element in place.

        Parameters
        ----------
        ch0 : MovingChunk
            Inputs at the initial time level (first row used).
        q0, v0 : ndarray, shape (n,)
            Initial displacement [m] and velocity [m/s].
        F_const : ndarray, shape (n,), optional
            Constant external load [N].

        Returns
        -------
        ndarray, shape (n,)
            ``M(t0)^{-1} (F(t0) - C(t0) v0 - K(t0) q0)`` [m/s^2].
        """
        Fc = None if F_const is None else np.asarray(F_const, dtype=float)
        return self._initial_acceleration(ch0, np.asarray(q0, dtype=float), np.asarray(v0, dtype=float), Fc)

    def _initial_acceleration(self, ch0, q0, v0, F_const):
        e = int(self._check_chunk(ch0)[0])
        M, C, K = self.M, self.C, self.K
        if ch0.has_blocks:
            M = M + self._scatter(self._blocks_full(ch0, 0, "M"), e)
            C = C + self._scatter(self._blocks_full(ch0, 0, "C"), e)
            K = K + self._scatter(self._blocks_full(ch0, 0, "K"), e)
        F = np.zeros(self.n + 1)
        np.add.at(F, self.gidx[e], np.asarray(ch0.f[0], float) * self.emask[e])
        F = F[:self.n]
        if F_const is not None:
            F = F + F_const
        rhs = F - C @ v0 - K @ q0
        if not np.any(rhs):
            return np.zeros(self.n)
        try:
            return spla.splu(sp.csc_matrix(M)).solve(rhs)
        except RuntimeError:
            raise SimulationError("the mass matrix is singular: cannot start from equilibrium", field="initial",
                                  expected="give every free DOF mass, or start with zero acceleration") from None

    def run(self, n_steps, schedule, *, q0=None, v0=None, acc0="equilibrium", out_dofs=(), F_const=None,
            method="woodbury", chunk=1024, progress=None, t0=0.0, store_states=False):
        """Integrate ``n_steps`` steps.

        Parameters
        ----------
        n_steps : int
            Number of time steps (``n_steps + 1`` time levels including t0).
        schedule : callable
            ``schedule(k0, k1) -> MovingChunk`` with the moving-element inputs at time
            levels ``k0 .. k1 - 1`` (level k is ``t0 + k dt``).
        q0, v0 : array_like, shape (n,), optional
            Initial displacement [m] and velocity [m/s]; zero by default (at rest).
        acc0 : {"equilibrium", "zero"} or array_like
            Initial acceleration: from Eq. 61, zero, or given [m/s^2].
        out_dofs : array_like of int
            Free-DOF indices to record at every level (-1 records zero).
        F_const : array_like, shape (n,), optional
            A constant external load [N] on the free DOFs.
        method : {"woodbury", "refactor"}
            Low-rank update of the once-factored matrix, or assemble and factor the full
            effective matrix every step (reference).
        chunk : int
            Time levels whose Woodbury operators are precomputed together (memory ~
            1.4 kB per level).
        progress : callable, optional
            Called with the number of steps done after every chunk.
        t0 : float
            Initial time [s], for error messages.
        store_states : bool
            Also return every displacement vector.

        Returns
        -------
        NewmarkRun

        Raises
        ------
        SimulationError
            When the state stops being finite, naming the time and the DOFs.
        """
        ns = int(n_steps)
        if ns < 1:
            raise GantryError("need at least one step", field="n_steps", value=n_steps, expected=">= 1")
        if method not in ("woodbury", "refactor"):
            raise GantryError("unknown integration method", field="method", value=method,
                              expected="woodbury or refactor")
        n, n1 = self.n, self.n + 1
        zeros = np.zeros(n)
        q0 = zeros if q0 is None else np.asarray(q0, dtype=float)
        v0 = zeros if v0 is None else np.asarray(v0, dtype=float)
        Fc = None if F_const is None else np.asarray(F_const, dtype=float)
        for name, x in (("q0", q0), ("v0", v0)) + ((("F_const", Fc),) if Fc is not None else ()):
            if x.shape != (n,) or not np.all(np.isfinite(x)):
                raise GantryError("initial vector must be finite, one value per free DOF", field=name,
                                  value=x.shape, expected=f"({n},) finite")
        ch0 = schedule(0, 1)
        if isinstance(acc0, str):
            if acc0 == "equilibrium":
                acc = self._initial_acceleration(ch0, q0, v0, Fc)
            elif acc0 == "zero":
                acc = zeros.copy()
            else:
                raise GantryError("unknown initial acceleration", field="acc0", value=acc0,
                                  expected="equilibrium, zero or an array")
        else:
            acc = np.asarray(acc0, dtype=float)
            if acc.shape != (n,) or not np.all(np.isfinite(acc)):
                raise GantryError("initial acceleration must be finite, one per free DOF", field="acc0",
                                  value=acc.shape, expected=f"({n},)")
        od = np.asarray(out_dofs, dtype=int).ravel()
        if od.size and (od.min() < -1 or od.max() >= n):
            raise GantryError("output DOF out of range", field="out_dofs", value=int(od.max()),
                              expected=f"free-DOF indices 0..{n - 1} or -1")
        out_idx = np.where(od >= 0, od, n)
        X = np.zeros((3, n1))
        X[0, :n], X[1, :n], X[2, :n] = q0, v0, acc
        out = np.empty((ns + 1, od.size))
        out[0] = X[0, out_idx]
        states = None
        if store_states:
            states = np.empty((ns + 1, n))
            states[0] = q0
        Fpad = np.zeros(n1)
        if Fc is not None:
            Fpad[:n] = Fc
        c = self.constants.a
        # rows: M-, C- and K-multipliers of the increment form's right-hand side
        coef = np.array([[0.0, c[2], c[3]], [0.0, c[4], c[5]], [1.0, 0.0, 0.0]])
        chunk = max(1, int(chunk))
        k = 0
        from threadpoolctl import threadpool_limits

        # the per-step work is a few small BLAS calls: threads only add overhead; an
        # overflowing state is reported by _blow_up, not as a numpy warning
        with threadpool_limits(limits=1), np.errstate(over="ignore", invalid="ignore"):
            while k < ns:
                k1 = min(ns, k + chunk)
                ch = schedule(k + 1, k1 + 1)
                if method == "woodbury":
                    self._run_chunk(X, ch, k, out, out_idx, coef, Fpad, states, t0)
                else:
                    self._run_chunk_refactor(X, ch, k, out, out_idx, coef, Fpad, states, t0)
                k = k1
                if progress is not None:
                    progress(k)
        if states is not None:
            states = np.ascontiguousarray(states)
        return NewmarkRun(out=out, q=X[0, :n].copy(), v=X[1, :n].copy(), a=X[2, :n].copy(), states=states)

    def _run_chunk(self, X, ch, k0, out, out_idx, coef, Fpad, states, t0):
        """Advance over one chunk with the low-rank update (:meth:`MovingNewmark.run_schedule`)."""
        self._check_chunk(ch)
        if ch.has_blocks:
            elem, fk, M3 = self.nm.prepare(ch.elem, ch.f, ch.U, ch.Vm, ch.Vc, ch.Vk)
        else:
            elem, fk, M3 = self.nm.prepare(ch.elem, ch.f)
        m = elem.size
        sl = slice(k0 + 1, k0 + 1 + m)
        st = states[sl] if states is not None else None
        status = self.nm.run_schedule(X, elem, fk, M3, Fpad, out_idx, out[sl], st)
        if status:
            self._blow_up(X[0], k0 + status, t0)

    def _run_chunk_refactor(self, X, ch, k0, out, out_idx, coef, Fpad, states, t0):
        """Advance over one chunk assembling and factoring the full matrix each step."""
        elem = self._check_chunk(ch)
        a0, _, a2, a3, _, _, a6, a7 = self.constants.a
        q, v, a = X[0], X[1], X[2]
        n = self.n
        for j in range(elem.size):
            e = int(elem[j])
            g, m = self.gidx[e], self.emask[e]
            r = coef @ X
            b = Fpad.copy()
            b += self._S @ r.ravel()
            np.add.at(b, g, np.asarray(ch.f[j], float) * m)
            A = self.A
            if ch.has_blocks:
                Mb = self._blocks_full(ch, j, "M")
                Cb = self._blocks_full(ch, j, "C")
                Kb = self._blocks_full(ch, j, "K")
                be = Mb @ r[0, g] + Cb @ r[1, g] - Kb @ r[2, g]
                np.add.at(b, g, be * m)
                A = (A + self._scatter(self._blocks_full(ch, j, "A"), e)).tocsc()
            d = np.zeros(n + 1)
            try:
                d[:n] = spla.splu(A).solve(b[:n])
            except RuntimeError:
                raise SimulationError("the effective matrix became singular", field="state",
                                      value=f"t = {t0 + (k0 + j + 1) * self.constants.dt:.6g} s") from None
            anew = a0 * d - a2 * v - a3 * a
            v += a6 * a + a7 * anew
            a[:] = anew
            q += d
            kk = k0 + j + 1
            out[kk] = q[out_idx]
            if states is not None:
                states[kk] = q[:n]
            if not math.isfinite(q.dot(q)):
                self._blow_up(q, kk, t0)

    def _blow_up(self, y, k, t0):
        t = t0 + k * self.constants.dt
        bad = np.flatnonzero(~np.isfinite(y[:self.n]))
        big = np.argsort(-np.abs(np.nan_to_num(y[:self.n], nan=np.inf)))[:3]
        pick = bad if bad.size else big
        names = [self.dof_names[i] if self.dof_names else f"free DOF {i}" for i in pick[:3]]
        what = f"{bad.size} non-finite entries" if bad.size else "entries beyond 1e154 (overflow)"
        raise SimulationError(
            f"the state blew up at t = {t:.6g} s (step {k}): displacement has {what}, first at "
            + ", ".join(names), field="state", value=f"t = {t:.6g} s",
            expected="finite displacements (smaller dt, check the load and the frame)")
