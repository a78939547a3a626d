"""The spectrum of the converged tangent along a run: a limit point, or lost stability?

Where a displacement-controlled run stops with Newton stagnating however small the
increment, the tangent tells which kind of point the path has reached. At a *limit
point* of the path in t the free tangent :math:`K_{ff}` becomes singular: an eigenvalue
passes through zero, min |λ| → 0, and a path-following (arc-length) method would carry
the run on. Where eigenvalues jump to negative real parts between neighbouring states
(as points switch between elastic and plastic loading) with min |λ| staying away from
zero, the equilibrium has lost stability without a singular tangent on the way, and no
parametrization of the path helps. Hill's condition for uniqueness, a positive definite
symmetric part :math:`(K + K^T)/2`, fails earlier.

:func:`run_spectra` records, at sampled converged steps of a run, from the dense
eigenvalues of :meth:`foamfe.solver.Solver.committed_stiffness`:

- ``min_abs``: :math:`\\min|\\lambda|`, and ``min_abs_ratio``, its ratio to the first
  sampled step's (a limit point drives it to 0);
- ``negative_real``: the number of eigenvalues with :math:`\\mathrm{Re}\\,\\lambda < 0`,
  and ``min_real``, the most negative real part;
- ``sym_negative``: the number of negative eigenvalues of the symmetric part, and
  ``sym_min``, the smallest;
- ``lost_ellipticity``: points of the state whose tangent has lost ellipticity.

Eigenvalues are in units of the mean :math:`|K_{ii}|` of the same matrix (for EFG that
mean includes the essential conditions' penalty terms, so compare EFG's values with
EFG's only).
"""

from __future__ import annotations

import logging
import time

import numpy as np
import scipy.sparse as sp

log = logging.getLogger(__name__)

#: the largest free block whose dense eigenvalues a study computes (about 100 s here)
MAX_DENSE = 6000


def spectrum(K: sp.spmatrix | np.ndarray) -> dict:
    """Stability indicators of a square tangent from its dense eigenvalues.

    Parameters
    ----------
    K : (n, n) matrix, n <= :data:`MAX_DENSE`.

    Returns
    -------
    dict: n, scale = mean |K_ii|, and, in units of scale, min_abs = min |λ(K)|,
    negative_real = #{Re λ(K) < 0}, min_real = min Re λ(K), sym_negative =
    #{λ((K + Kᵀ)/2) < 0}, sym_min = min λ((K + Kᵀ)/2).
    """
    A = K.toarray() if sp.issparse(K) else np.asarray(K, dtype=float)
    n = A.shape[0]
    if A.ndim != 2 or A.shape[1] != n:
        raise ValueError(f"spectrum: a square matrix is needed, got shape {A.shape}")
    if n > MAX_DENSE:
        raise ValueError(f"spectrum: n = {n} > {MAX_DENSE} is too large for dense "
                         "eigenvalues (use a coarser mesh)")
    scale = float(np.abs(np.diag(A)).mean())
    lam = np.linalg.eigvals(A) / scale
    sym = np.linalg.eigvalsh(0.5 * (A + A.T)) / scale
    return {"n": n, "scale": scale, "min_abs": float(np.abs(lam).min()),
            "negative_real": int(np.count_nonzero(lam.real < 0)),
            "min_real": float(lam.real.min()),
            "sym_negative": int(np.count_nonzero(sym < 0)), "sym_min": float(sym.min())}


def run_spectra(case, method: str, every: int, last: int) -> dict:
    """Run ``case`` with ``method`` and take :func:`spectrum` of the converged tangent at
    every ``every``-th step and at each of the ``last`` steps before the run's end.

    The matrices are kept during the run (they are small where the dense eigenvalues
    are affordable) and their spectra computed after it, when the last steps are known.

    Returns
    -------
    dict: method, status, reason, t, steps, wall (s of the run), spectra_wall (s),
    rows (one per sampled step: step, t, displacement, force, lost_ellipticity and the
    keys of :func:`spectrum`, with min_abs_ratio).
    """
    from compare.run import build_solver, lost_ellipticity

    solver = build_solver(case, method)
    if len(solver.free) > MAX_DENSE:
        raise ValueError(f"{method}: {len(solver.free)} free DOFs > {MAX_DENSE}: too many "
                         "for dense eigenvalues (use a coarser mesh)")
    kept: dict[int, tuple] = {}

    def on_step(rec) -> None:
        kept[rec.step] = (rec, solver.committed_stiffness(), lost_ellipticity(solver))
        for s in [s for s in kept if s % every and s <= rec.step - last]:
            del kept[s]  # neither a sampled step nor one of the last

    t0 = time.perf_counter()
    status, reason = solver.run(callback=on_step)
    wall, t1 = time.perf_counter() - t0, time.perf_counter()
    rows = []
    for step in sorted(kept):
        rec, K, lost = kept[step]
        rows.append(dict(step=step, t=rec.t, displacement=rec.displacement, force=rec.force,
                         lost_ellipticity=lost, **spectrum(K)))
        rows[-1]["min_abs_ratio"] = rows[-1]["min_abs"] / rows[0]["min_abs"]
    log.info("  spectrum: %s %s at t = %.4g, %d spectra in %.0f s", method, status,
             solver.t, len(rows), time.perf_counter() - t1)
    return dict(method=method, status=status, reason=reason, t=solver.t, steps=solver.step,
                wall=wall, spectra_wall=time.perf_counter() - t1, rows=rows)
