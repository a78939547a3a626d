"""Sparse LU for the non-symmetric tangent (never Cholesky or CG: the flow rule is
non-associated and friction is non-symmetric), optionally reused as the preconditioner
of a Krylov iteration across Newton's tangents (see :class:`LinearSolver`)."""

from __future__ import annotations

import functools
import logging
import os

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

log = logging.getLogger(__name__)


@functools.cache
def single_thread_openblas() -> bool:
    """Limit numpy's and scipy's OpenBLAS to one thread, once per process.

    OpenBLAS's worker threads busy-wait for a while after each threaded call (a residual
    evaluation makes some), and on a 2-core machine they take the cores from the LU
    that follows: one pardiso factorization of the 26k-DOF FEM tangent took
    0.04-0.10 s right after a residual evaluation, 0.020-0.025 s alone, after a 0.2 s
    pause, or with OpenBLAS on one thread. The parallel work of a run is in numba and
    MKL, not in OpenBLAS. Skipped (False) when the environment sets
    ``OPENBLAS_NUM_THREADS`` (the user's choice wins) or threadpoolctl is missing.
    """
    if "OPENBLAS_NUM_THREADS" in os.environ:
        return False
    try:
        from threadpoolctl import ThreadpoolController
    except ImportError:
        return False
    # only OpenBLAS: MKL (pardiso) is a 'blas' library too and keeps its threads
    ThreadpoolController().select(internal_api="openblas").limit(limits=1)
    return True


def pardiso_available() -> bool:
    """Whether pypardiso imports (not only installed: its MKL must load too)."""
    try:
        import pypardiso  # noqa: F401  (heavy: imported only when asked for)
    except Exception as err:  # ImportError, or OSError from a broken MKL
        log.debug("pypardiso unavailable: %s", err)
        return False
    return True


def structurally_symmetric(K: sp.csr_matrix) -> bool:
    """Whether the sparsity pattern of K equals that of K^T (explicit zeros included)."""
    S = K if K.has_sorted_indices else K.sorted_indices()
    T = K.T.tocsr()
    T.sort_indices()
    return np.array_equal(S.indptr, T.indptr) and np.array_equal(S.indices, T.indices)


def _new_pardiso_solver(mtype: int):
    """A pypardiso solver for real matrices of pardiso type ``mtype``: 1 (structurally
    symmetric) or 11 (general non-symmetric).

    pypardiso locates mkl_rt anew for every solver (``find_library`` and a recursive
    glob of the environment: 0.35 s measured here); the library its module-level
    solver already loaded is passed on through ``PYPARDISO_MKL_RT`` instead.
    """
    import pypardiso

    path = getattr(getattr(pypardiso.ps, "libmkl", None), "_name", None)
    if path is None or "PYPARDISO_MKL_RT" in os.environ:
        return pypardiso.PyPardisoSolver(mtype=mtype)
    os.environ["PYPARDISO_MKL_RT"] = path
    try:
        return pypardiso.PyPardisoSolver(mtype=mtype)
    finally:
        del os.environ["PYPARDISO_MKL_RT"]


#: pardiso's iparm (1-based): fill-in reducing ordering (0 minimum degree, 2 or 3 nested
#: dissection), maximum iterative refinement steps, factorization Mflop reported by the
#: analysis
ORDERING, REFINEMENT, FLOPS = 2, 8, 19


def _analysed_solver(K: sp.csr_matrix):
    """A pardiso solver whose symbolic analysis of K's pattern (phase 11) is done, with
    the fill-in reducing ordering that needs fewer factorization flops.

    Nested dissection (METIS, pardiso's default) suits the sparse rows of finite
    elements; minimum degree suits the dense rows of EFG (a cell's row spans 50-90
    nodes): measured here, minimum degree needs 40-55 % more flops on FEM tangents (3.9k
    and 12.7k DOFs) and 22-39 % fewer on EFG tangents (1.7k-4k DOFs: the indentation
    tangent's factorization and solve 0.264 s -> 0.170 s), but 21 % more on the EFG
    tangent of 26k DOFs: the better ordering depends on the size, so both analyses are
    made, once per pattern, and the worse is freed. The type follows the pattern: 1
    (structurally symmetric, every tangent here: node pairs both ways) skips the
    weighted matching of the general type 11 (13-43 % faster); type 1 on a
    non-symmetric pattern is undefined (pardiso crashed).

    Iterative refinement is left to pardiso's automatic rule (iparm(8) = 0: two steps
    only after perturbed pivots) instead of its default of two steps on every solve,
    which took 26 % of the EFG indentation's factorization and solve (0.172 -> 0.127 s)
    without lowering |K x - b| (2e-11 either way).
    """
    mtype = 1 if structurally_symmetric(K) else 11
    nested = _analyse(_new_pardiso_solver(mtype), K)
    minimum = _new_pardiso_solver(mtype)
    minimum.iparm[:] = nested.iparm  # the defaults the first analysis filled in
    minimum.set_iparm(ORDERING, 0)
    minimum.set_iparm(FLOPS, -1)  # < 0: report (the copy holds the first report)
    _analyse(minimum, K, nested)
    keep, drop = ((minimum, nested) if minimum.get_iparm(FLOPS) < nested.get_iparm(FLOPS)
                  else (nested, minimum))
    drop.free_memory(everything=True)
    keep.set_iparm(REFINEMENT, 0)
    return keep


def _analyse(ps, K: sp.csr_matrix, *others):
    """Pardiso's symbolic analysis (phase 11) of K by ``ps``; on failure the memory of
    ``ps`` and of the ``others`` is released before the error propagates."""
    ps._check_A(K)
    ps.set_phase(11)
    try:
        ps._call_pardiso(K, ps._check_b(K, np.zeros(K.shape[0])))
    except Exception:
        for solver in (ps, *others):
            solver.free_memory(everything=True)
        raise
    return ps


class LinearSolver:
    """Solve K x = b with pypardiso when installed (``auto``), else SuperLU.

    SuperLU uses the MMD ordering on the pattern of K + K^T, which suits the
    structurally symmetric matrices of finite elements.

    ``krylov_reuse`` k > 0 keeps the LU factors of an earlier K as the preconditioner of
    a Krylov iteration on the new K of the same pattern (pardiso's CGS; with SuperLU,
    GMRES), stopped at :math:`|K x - b| \\le` :attr:`KRYLOV_TOL` :math:`|b|`.
    Successive Newton tangents differ little, so a few iterations replace a
    factorization; K is factorized anew when the previous solve needed more than k
    iterations or the iteration did not reach the tolerance (the result is checked,
    :math:`|K x - b|`, whatever the method). The converged answer is the same, but the
    iterates differ at the 1e-4 level, so runs with and without it, or restarted from a
    checkpoint (fresh factors), agree to the Newton tolerance, not to round-off.
    """

    #: relative residual of the Krylov solves: an inexact Newton step with
    #: |K du + R| <= 1e-4 |R| changes Newton's contraction by at most that factor
    KRYLOV_TOL = 1e-4

    def __init__(self, kind: str = "auto", krylov_reuse: int = 0):
        if kind not in ("auto", "superlu", "pardiso"):
            raise ValueError(f"linear_solver must be auto, superlu or pardiso, not {kind!r}")
        if kind == "pardiso" and not pardiso_available():
            raise ValueError("linear_solver = 'pardiso' but pypardiso is not installed "
                             "(pip install pypardiso, or use 'auto' or 'superlu')")
        self.kind = "pardiso" if kind == "pardiso" or (kind == "auto" and pardiso_available()) else "superlu"
        single_thread_openblas()
        self._pardiso = None
        self._pattern: tuple[np.ndarray, np.ndarray] | None = None
        self._factored = None  # the last factorized K (pardiso) or its SuperLU factors
        if krylov_reuse < 0:
            raise ValueError(f"krylov_reuse must be >= 0, not {krylov_reuse}")
        self.krylov_reuse = krylov_reuse
        self._krylov_iterations = 0   # of the last Krylov solve (0: it factorized)
        #: counts of the solves so far: factorizations and Krylov solves with their
        #: iterations (reported by the run and the benchmark). Pardiso's CGS may
        #: refactorize by a rule of MKL's own and report one iteration (seen in 1 of
        #: 10-16 test runs): such a solve counts as a Krylov solve.
        self.stats = {"factorizations": 0, "krylov_solves": 0, "krylov_iterations": 0}

    def solve(self, K: sp.csr_matrix, b: np.ndarray) -> np.ndarray:
        """x with K x = b; raises ``np.linalg.LinAlgError`` if K is singular."""
        if self._may_reuse(K):
            x = self._krylov(K, b)
            if x is not None:
                return x
        self._factored = None
        self._krylov_iterations = 0
        self.stats["factorizations"] += 1
        if self.kind == "pardiso":
            K = K.tocsr()
            x = self._solve_pardiso(K, b)
            self._factored = K
        else:
            try:
                lu = spla.splu(K.tocsc(), permc_spec="MMD_AT_PLUS_A")
            except RuntimeError as err:  # "Factor is exactly singular"
                raise np.linalg.LinAlgError(str(err)) from err
            x = lu.solve(b)
            self._factored = lu
        return self._finite(x)

    def _may_reuse(self, K: sp.csr_matrix) -> bool:
        """Krylov reuse is on, factors exist for K's pattern, and the last solve was a
        factorization or needed at most ``krylov_reuse`` iterations."""
        if not self.krylov_reuse or self._factored is None \
                or self._krylov_iterations > self.krylov_reuse:
            return False
        if self.kind == "superlu":
            return self._factored.shape == K.shape
        return self._pattern is not None and np.array_equal(self._pattern[0], K.indptr) \
            and np.array_equal(self._pattern[1], K.indices)

    def _krylov(self, K: sp.csr_matrix, b: np.ndarray) -> np.ndarray | None:
        """x from the Krylov iteration preconditioned by the kept factors, or None when
        it does not reach :attr:`KRYLOV_TOL` (the caller factorizes).

        Pardiso runs CGS itself (iparm(4) = 10 L + 1 for a tolerance 1e-L; measured
        here, its iteration costs a tenth of a factorization on EFG tangents, against a
        third for GMRES driven from Python with pardiso's substitutions); with SuperLU,
        GMRES of at most ``krylov_reuse`` + 1 iterations.
        """
        bn = np.linalg.norm(b)
        if bn == 0.0:
            return np.zeros_like(b)
        if self.kind == "pardiso":
            from pypardiso.pardiso_wrapper import PyPardisoError

            ps = self._pardiso
            ps.set_iparm(4, 10 * round(-np.log10(self.KRYLOV_TOL)) + 1)
            try:
                ps._check_A(K)
                ps.set_phase(23)
                x = ps._call_pardiso(K, ps._check_b(K, b))
            except PyPardisoError:  # (seen: error -4 on an EFG Hertz tangent)
                x = np.full_like(b, np.nan)
            finally:
                ps.set_iparm(4, 0)
            iterations = int(ps.get_iparm(20))  # > 0: CGS iterations; < 0: CGS failed
            self._factored = K
        else:
            count = [0]

            def counted(_):
                count[0] += 1
            M = spla.LinearOperator(K.shape, self._factored.solve, dtype=float)
            x, _ = spla.gmres(K, b, M=M, rtol=self.KRYLOV_TOL, atol=0.0,
                              restart=self.krylov_reuse + 1, maxiter=1, callback=counted,
                              callback_type="pr_norm")
            iterations = count[0]
        ok = np.all(np.isfinite(x)) and np.linalg.norm(K @ x - b) <= 2 * self.KRYLOV_TOL * bn
        if not ok:
            self._krylov_iterations = self.krylov_reuse + 1
            return None
        if iterations < 0:  # CGS failed and MKL factorized K (its preconditioner is the
            # LU "of the first step or the last step with a failure"): fresh factors
            self._krylov_iterations = 0
            self.stats["factorizations"] += 1
            return x
        self._krylov_iterations = max(iterations, 1)
        self.stats["krylov_solves"] += 1
        self.stats["krylov_iterations"] += iterations
        return x

    def resolve(self, b: np.ndarray) -> np.ndarray:
        """x with K x = b for the K of the last :meth:`solve`, reusing its factors
        (forward and back substitution only: modified Newton)."""
        if self._factored is None:
            raise RuntimeError("resolve: no factorized matrix (call solve first)")
        if self.kind == "superlu":
            return self._finite(self._factored.solve(b))
        ps = self._pardiso
        ps.set_phase(33)
        return self._finite(ps._call_pardiso(self._factored, ps._check_b(self._factored, b)))

    @staticmethod
    def _finite(x: np.ndarray) -> np.ndarray:
        if not np.all(np.isfinite(x)):
            raise np.linalg.LinAlgError("the tangent is singular (non-finite solution)")
        return x

    def _solve_pardiso(self, K: sp.csr_matrix, b: np.ndarray) -> np.ndarray:
        """Pardiso with the symbolic analysis (ordering, fill-in) done once per sparsity
        pattern: Newton's tangents share one pattern, so later solves only refactorize
        numerically (phase 23)."""
        from pypardiso.pardiso_wrapper import PyPardisoError

        new_pattern = self._pattern is None or not (
            np.array_equal(self._pattern[0], K.indptr)
            and np.array_equal(self._pattern[1], K.indices))
        try:
            if new_pattern:
                if self._pardiso is not None:
                    self._pardiso.free_memory(everything=True)
                self._pardiso = None  # (stays None if the analysis fails)
                self._pardiso = _analysed_solver(K)
                self._pattern = (K.indptr.copy(), K.indices.copy())
            ps = self._pardiso
            ps._check_A(K)
            ps.set_phase(23)
            return ps._call_pardiso(K, ps._check_b(K, b))
        except PyPardisoError as err:
            self._pattern = None
            raise np.linalg.LinAlgError(f"pardiso: {err}") from err
