r"""The spectrum of the converged tangent along a run: a limit point, or lost stability?

Where a displacement-controlled run stops with Newton stagnating however small the
increment, the tangent tells which kind of point the path has reached. At a *limit
point* of the path in t the free tangent :math:`K_{ff}` becomes singular: an eigenvalue
passes through zero, min |λ| → 0, and a path-following (arc-length) method would carry
the run on. Where eigenvalues jump to negative real parts between neighbouring states
(as points switch between elastic and plastic loading) with min |λ| staying away from
zero, the equilibrium has lost stability without a singular tangent on the way, and no
parametrization of the path helps. Hill's condition for uniqueness, a positive definite
symmetric part :math:`(K + K^T)/2`, fails earlier.

The eigenvalues are those of :math:`K \phi = \lambda M \phi` with the consistent mass
matrix of unit density :math:`M = \int_{\Omega_0} N^T N \, dV` on the same free DOFs:
the linearized dynamics :math:`M \ddot u + K u = 0` of the discretization, whose
eigenvalues do not depend on the basis of its space (FEM's nodal values, EFG's MLS
parameters), unlike those of K alone. λ is in MPa/mm² (ω² for a density of 1). A real
λ < 0 is a divergence, a complex pair with Re λ < 0 a flutter instability. The number of
negative eigenvalues of the symmetric part is the same for K and for
:math:`L^{-1} K L^{-T}` (:math:`M = L L^T`; Sylvester's law of inertia).

:func:`run_spectra` records, at sampled converged steps of a run, from
:meth:`foamfe.solver.Solver.committed_stiffness` (Newton's tangent at the converged
iterate):

- ``min_abs``: min |λ|, and ``min_abs_ratio``, its ratio to the first sampled step's (a
  limit point drives it to 0);
- ``negative_real``: the number of eigenvalues with Re λ < 0; ``min_real`` and
  ``min_real_imag``: the real and imaginary parts of the one with the most negative real
  part;
- ``sym_negative``: the number of negative eigenvalues of the symmetric part, and
  ``sym_min``, the smallest (of :math:`L^{-1} K L^{-T}`);
- ``lost_ellipticity``: points of the state whose tangent has lost ellipticity.

The smallest |λ| can belong to a global mode that the localizing zone does not move (on
the indentation 7.0–7.2e-3 MPa/mm² in every run, FEM and EFG); the counts of unstable
eigenvalues are the indicators to compare.
"""

from __future__ import annotations

import logging
import time

import numpy as np
import scipy.linalg as sl
import scipy.sparse as sp

log = logging.getLogger(__name__)

#: the largest free block whose dense eigenvalues a study computes (about 100 s here)
MAX_DENSE = 6000


def _check_size(n: int) -> None:
    if n > MAX_DENSE:
        raise ValueError(f"spectrum: {n} free DOFs > {MAX_DENSE}: too many for dense "
                         "eigenvalues (use a coarser mesh)")


def consistent_mass(disc, free: np.ndarray) -> np.ndarray:
    """Dense consistent mass matrix of unit density on the DOFs ``free``,

    .. math:: M_{(2I+c)(2J+c)} = \\sum_p w_p N_I(x_p) N_J(x_p), \\quad c = 0, 1,

    from the volume points of ``disc`` (FEM or EFG alike: weights 2πR dA, shape
    functions at the points; DOF 2I + c is component c of node or parameter I).
    """
    pts = disc.volume
    n, k = pts.N.shape
    Np = sp.csr_matrix((pts.N.ravel(), (np.repeat(np.arange(n), k), pts.nodes.ravel())),
                       shape=(n, disc.nnodes))   # padded entries add zeros
    scalar = (Np.T @ sp.diags(pts.weight) @ Np).tocsr()
    M = sp.kron(scalar, sp.identity(2), format="csr")
    return M[free][:, free].toarray()


def spectrum(K: sp.spmatrix | np.ndarray, M: np.ndarray) -> dict:
    """Stability indicators of a tangent from the eigenvalues of :math:`K\\phi = \\lambda
    M \\phi`, computed as those of :math:`L^{-1} K L^{-T}` with :math:`M = L L^T`.

    Parameters
    ----------
    K : (n, n) tangent, n <= :data:`MAX_DENSE`.
    M : (n, n) symmetric positive definite mass matrix (:func:`consistent_mass`).

    Returns
    -------
    dict
        n; min_abs = min |λ|; negative_real = #{Re λ < 0}; min_real, min_real_imag =
        the real part and the modulus of the imaginary part of the λ with the smallest
        real part; sym_negative and sym_min: the count of negative eigenvalues of the
        symmetric part of :math:`L^{-1} K L^{-T}` and the smallest of them.
    """
    A = K.toarray() if sp.issparse(K) else np.asarray(K, dtype=float)
    if A.ndim != 2 or A.shape[0] != A.shape[1] or np.shape(M) != A.shape:
        raise ValueError(f"spectrum: square K and M of one size are needed, got "
                         f"{A.shape} and {np.shape(M)}")
    _check_size(A.shape[0])
    try:
        L = sl.cholesky(M, lower=True)
    except np.linalg.LinAlgError:
        raise ValueError("spectrum: the mass matrix is not positive definite") from None
    B = sl.solve_triangular(L, sl.solve_triangular(L, A, lower=True).T, lower=True).T
    lam = np.linalg.eigvals(B)
    sym = np.linalg.eigvalsh(0.5 * (B + B.T))
    i = int(np.argmin(lam.real))
    return {"n": A.shape[0], "min_abs": float(np.abs(lam).min()),
            "negative_real": int(np.count_nonzero(lam.real < 0)),
            "min_real": float(lam[i].real), "min_real_imag": float(abs(lam[i].imag)),
            "sym_negative": int(np.count_nonzero(sym < 0)), "sym_min": float(sym.min())}


def prune(kept: dict, step: int, every: int, last: int) -> None:
    """Drop from ``kept`` (by step) what is neither a multiple of ``every`` nor among the
    ``last`` steps up to ``step``."""
    for s in [s for s in kept if s % every and s <= step - last]:
        del kept[s]


def run_spectra(case, method: str, every: int, last: int) -> dict:
    """Run ``case`` with ``method`` and take :func:`spectrum` of the converged tangent at
    every step that is a multiple of ``every`` and at each of the ``last`` steps before
    the run's end.

    The matrices are kept during the run (they are small where the dense eigenvalues
    are affordable) and their spectra computed after it, when the last steps are known.

    Parameters
    ----------
    case : a validated case (:func:`foamfe.case.load_case`).
    method : "fem" or "efg".
    every, last : the sampling (positive integers).

    Returns
    -------
    dict
        method, status, reason, t, steps; wall: s of the run without the sampling's own
        work; spectra_wall (s); rows, one per sampled step: step, t, displacement,
        force, lost_ellipticity, the keys of :func:`spectrum` and min_abs_ratio.
    """
    from compare.run import build_solver, lost_ellipticity

    solver = build_solver(case, method)
    _check_size(len(solver.free))
    kept: dict[int, tuple] = {}
    sampling = [0.0]

    def on_step(rec) -> None:
        t0 = time.perf_counter()
        kept[rec.step] = (rec, solver.committed_stiffness(), lost_ellipticity(solver))
        prune(kept, rec.step, every, last)
        sampling[0] += time.perf_counter() - t0

    t0 = time.perf_counter()
    status, reason = solver.run(callback=on_step)
    wall, t1 = time.perf_counter() - t0 - sampling[0], time.perf_counter()
    M = consistent_mass(solver.problem.disc, solver.free)
    rows = []
    for step in sorted(kept):
        rec, K, lost = kept[step]
        rows.append(dict(step=step, t=rec.t, displacement=rec.displacement, force=rec.force,
                         lost_ellipticity=lost, **spectrum(K, M)))
        rows[-1]["min_abs_ratio"] = rows[-1]["min_abs"] / rows[0]["min_abs"]
    log.info("  spectrum: %s %s at t = %.4g, %d spectra in %.0f s", method, status,
             solver.t, len(rows), time.perf_counter() - t1)
    return dict(method=method, status=status, reason=reason, t=solver.t, steps=solver.step,
                wall=wall, spectra_wall=time.perf_counter() - t1, rows=rows)
