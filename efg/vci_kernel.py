"""Compiled (numba, optional) volume sums and corrections of :mod:`efg.vci`.

The same quantities as the numpy reference, entry by entry over the support entries
(point, slot) with N != 0 of the volume points: the moment matrices
:math:`M_I = \\sum w\\, q q^T` and the volume parts of the integration-constraint
residuals, then the corrected test gradients
:math:`\\tilde\\nabla\\Phi_I = \\nabla\\Phi_I + \\sum_\\beta c_{I\\beta}\\, q_\\beta(x)`. The
sums into the nodes conflict between points, so each of two threads sums half of the
points into arrays of its own, one pass without temporaries; the corrections run over
all threads (the 1.4M support entries of a 26k-DOF cylinder, one thread: 0.05 s for
the sums and 0.03 s for the corrections, against 0.64 s for the numpy passes; the VCI
set-up there 1.99e5 -> 2.27e5 points/s on two threads).
Switched by :mod:`foamfe.kernels`; importing this module imports numba.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange


@njit(cache=True, nogil=True, error_model="numpy")
def _monomials(xi, eta, h, ea, eb, q, q_R, q_Z, xp, ep):
    """q = ξ^a η^b and its R, Z derivatives for the exponent pairs (ea, eb), with the
    powers of ξ and η in the scratch arrays xp, ep (products: ``**`` calls pow)."""
    xp[0] = ep[0] = 1.0
    for i in range(1, xp.shape[0]):
        xp[i] = xp[i - 1] * xi
        ep[i] = ep[i - 1] * eta
    for i in range(ea.shape[0]):
        a, b = ea[i], eb[i]
        q[i] = xp[a] * ep[b]
        q_R[i] = a * xp[a - 1] * ep[b] / h if a > 0 else 0.0
        q_Z[i] = b * xp[a] * ep[b - 1] / h if b > 0 else 0.0


@njit(cache=True, nogil=True, error_model="numpy")
def _scratch(ea, eb):
    """Work arrays of :func:`_monomials`: q, q_R, q_Z (nq,) and the powers xp, ep."""
    nq, npow = ea.shape[0], max(ea.max(), eb.max()) + 1
    return np.empty(nq), np.empty(nq), np.empty(nq), np.empty(npow), np.empty(npow)


@njit(cache=True, nogil=True, error_model="numpy")
def _volume_sums(R, Z, w, rows, N, dN_dR, dN_dZ, nodes, radii, ea, eb, M, res_R, res_Z,
                 start, stop):
    """The sums of :func:`volume_sums` over the points start <= p < stop."""
    nq = ea.shape[0]
    q, q_R, q_Z, xp, ep = _scratch(ea, eb)
    for p in range(start, stop):
        wp = w[p]
        for j in range(N.shape[1]):
            Nv = N[p, j]
            if Nv == 0.0:
                continue
            node = rows[p, j]
            h = radii[node]
            _monomials((R[p] - nodes[node, 0]) / h, (Z[p] - nodes[node, 1]) / h, h, ea, eb,
                       q, q_R, q_Z, xp, ep)
            gR = dN_dR[p, j] + Nv / R[p]
            gZ = dN_dZ[p, j]
            for a in range(nq):
                wa = wp * q[a]
                for b in range(nq):
                    M[node, a, b] += wa * q[b]
                res_R[node, a] -= wp * (gR * q[a] + Nv * q_R[a])
                res_Z[node, a] -= wp * (gZ * q[a] + Nv * q_Z[a])


@njit(cache=True, nogil=True, parallel=True, error_model="numpy")
def volume_sums(R, Z, w, rows, N, dN_dR, dN_dZ, nodes, radii, ea, eb, M, res_R, res_Z):
    """M[I] += w q q^T, res_R[I] -= w ((Φ_,R + Φ/R) q + Φ q_,R), res_Z[I] -= w (Φ_,Z q
    + Φ q_,Z) over the entries with N != 0 (the arrays are zeroed by the caller): the
    two halves of the points into their own arrays on two threads, then added (the
    same sums whatever the number of threads)."""
    n = N.shape[0]
    M1, res_R1, res_Z1 = np.zeros_like(M), np.zeros_like(res_R), np.zeros_like(res_Z)
    for h in prange(2):
        if h == 0:
            _volume_sums(R, Z, w, rows, N, dN_dR, dN_dZ, nodes, radii, ea, eb, M, res_R,
                         res_Z, 0, n // 2)
        else:
            _volume_sums(R, Z, w, rows, N, dN_dR, dN_dZ, nodes, radii, ea, eb, M1, res_R1,
                         res_Z1, n // 2, n)
    M += M1
    res_R += res_R1
    res_Z += res_Z1


@njit(cache=True, nogil=True, parallel=True, error_model="numpy")
def corrected_gradients(R, Z, rows, N, nodes, radii, ea, eb, c_R, c_Z, dR_test, dZ_test):
    """dR_test[p, j] += q(x_p) . c_R[I], dZ_test likewise, at the entries with N != 0
    (64 blocks of points over numba's threads)."""
    nq, n, nblocks = ea.shape[0], N.shape[0], 64
    for blk in prange(nblocks):
        q, q_R, q_Z, xp, ep = _scratch(ea, eb)
        for p in range(blk * n // nblocks, (blk + 1) * n // nblocks):
            for j in range(N.shape[1]):
                if N[p, j] == 0.0:
                    continue
                node = rows[p, j]
                h = radii[node]
                _monomials((R[p] - nodes[node, 0]) / h, (Z[p] - nodes[node, 1]) / h, h, ea,
                           eb, q, q_R, q_Z, xp, ep)
                sR = 0.0
                sZ = 0.0
                for a in range(nq):
                    sR += q[a] * c_R[node, a]
                    sZ += q[a] * c_Z[node, a]
                dR_test[p, j] += sR
                dZ_test[p, j] += sZ
