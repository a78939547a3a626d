"""The shared solver: Newton variants (modified Newton, Krylov reuse), its timings and
its first-step predictor."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np
import pytest

from foamfe.case import build_material, build_mesh, load_case
from foamfe.fem import fem_discretization
from foamfe.problem import build_problem, solver_settings
from foamfe.solver import TIMED_PARTS, Solver

CASE = Path(__file__).resolve().parents[1] / "cases" / "verify" / "homogeneous_compression.toml"


def _solver(steps: int, setting: str) -> Solver:
    """The homogeneous compression, tight tolerances, fixed steps, one solver setting."""
    case = load_case(CASE, overrides=["contact.tol_gap=1e-7", "loading.adaptive=false",
                                      f"loading.steps={steps}", "solver.tol=1e-9", setting])
    return Solver(build_problem(case, fem_discretization(build_mesh(case)),
                                build_material(case)), solver_settings(case))


def _forces(solver: Solver) -> list[float]:
    status, reason = solver.run()
    assert status == "finished", reason
    return [r.force for r in solver.history]


def _run(tangent_every: int):
    solver = _solver(80, f"solver.tangent_every={tangent_every}")
    calls = {"solve": 0, "resolve": 0}
    for name in calls:
        original = getattr(solver.linear, name)

        def counted(*args, _name=name, _original=original, **kwargs):
            calls[_name] += 1
            return _original(*args, **kwargs)
        setattr(solver.linear, name, counted)
    return _forces(solver), calls


def test_modified_newton_reaches_the_same_answer_with_fewer_factorizations():
    """Reusing the factors changes the path of the iterates, not the converged answer
    (both to |R|/ref <= 1e-9 on the same steps): forces agree to 1e-7 at every step."""
    full, full_calls = _run(1)
    modified, calls = _run(4)
    assert full_calls["resolve"] == 0
    assert calls["resolve"] > 0 and calls["solve"] < full_calls["solve"]
    assert modified == pytest.approx(full, rel=1e-7)


def test_krylov_reuse_reaches_the_same_answer_with_fewer_factorizations():
    """Krylov solves preconditioned by kept factors replace most factorizations; every
    step still converges to |R|/ref <= 1e-9, so the forces agree to 1e-7."""
    def run(reuse: int):
        solver = _solver(40, f"solver.krylov_reuse={reuse}")
        return _forces(solver), solver.linear.stats

    full, full_stats = run(0)
    reused, stats = run(6)
    assert full_stats["krylov_solves"] == 0
    assert stats["krylov_solves"] > 0
    assert stats["factorizations"] < full_stats["factorizations"] / 2
    assert reused == pytest.approx(full, rel=1e-7)


def test_adaptive_increments_respect_the_cap_and_resume_after_outputs():
    """Adaptive stepping grows the increment up to ``loading.max_increment``; a step
    shortened to land on an output time does not shrink the next one."""
    case = load_case(CASE, overrides=["loading.steps=20", "loading.outputs=3",
                                      "loading.max_increment=0.15"])
    solver = Solver(build_problem(case, fem_discretization(build_mesh(case)),
                                  build_material(case)), solver_settings(case))
    _forces(solver)
    dts = [r.dt for r in solver.history]
    assert max(dts) == pytest.approx(0.15)
    assert all(dt <= 0.15 + 1e-12 for dt in dts)
    shortened = [i for i in range(1, len(dts) - 1)
                 if solver.history[i].output and dts[i] < dts[i - 1]]
    assert shortened  # the outputs at t = 1/3, 2/3 cut steps short here (to 0.004, 0.033)
    for i in shortened:
        assert dts[i + 1] >= dts[i - 1]  # the next resumes the planned size (0.15)


def test_warm_started_local_solves_leave_the_run_unchanged():
    """The solver starts each material update's local solves from the multipliers of
    the last evaluation (of the last step at a step's start): the same steps, iterations
    and forces to 1e-10 as a run whose material ignores the guess."""
    def run(warm: bool):
        solver = _solver(40, "solver.tol=1e-9")
        mat, seen = solver.problem.material, []
        update = mat.update

        def counted(F, state, tangent=True, dt=None, guess=None):
            seen.append(guess is not None)
            return update(F, state, tangent, dt, guess if warm else None)
        mat.update = counted
        forces = _forces(solver)
        return forces, solver.total_iterations, seen

    warm, its_warm, seen = run(True)
    cold, its_cold, _ = run(False)
    assert sum(seen) > len(seen) / 2
    assert its_warm == its_cold
    assert warm == pytest.approx(cold, rel=1e-10)


def test_a_restart_from_a_checkpoint_continues_the_same_run():
    """Stopped after 15 of 40 steps, checkpointed and resumed in a new solver: the same
    later steps, iterations and forces (1e-9) as the run without the interruption. The
    checkpoint holds all a step starts from: u, the last increment (the predictor; the
    test fails without it), the material state, the contact multipliers and history."""
    whole = _solver(40, "solver.tol=1e-9")
    forces = _forces(whole)
    first = _solver(40, "solver.tol=1e-9")
    first.settings = dataclasses.replace(first.settings, max_steps=15)
    status, _ = first.run()
    assert status == "stopped" and first.step == 15
    data = {k: np.array(v) for k, v in first.checkpoint().items()}  # as the npz keeps it
    resumed = _solver(40, "solver.tol=1e-9")
    resumed.restore(data)
    assert resumed.timings == first.timings  # the counts continue from the checkpoint
    later = _forces(resumed)
    assert [r.iterations for r in resumed.history] == \
        [r.iterations for r in whole.history[15:]]
    assert later == pytest.approx(forces[15:], rel=1e-9)
    assert resumed.linear.stats == whole.linear.stats


def test_a_restart_of_an_adaptive_run_takes_the_same_steps():
    """The checkpoint that a step's callback takes (as ``compare.run`` writes it) holds
    the next step's increment: a run interrupted there and resumed takes the same
    increments as the whole run (it took the last step's, 1.5 times smaller, before)."""
    def adaptive():
        case = load_case(CASE, overrides=["loading.steps=40", "loading.outputs=2",
                                          "solver.tol=1e-9", "contact.tol_gap=1e-7"])
        return Solver(build_problem(case, fem_discretization(build_mesh(case)),
                                    build_material(case)), solver_settings(case))

    whole = adaptive()
    _forces(whole)
    grown = [i for i in range(1, len(whole.history))
             if whole.history[i].dt > whole.history[i - 1].dt * 1.01]
    assert grown and grown[0] < len(whole.history) - 1
    stop = grown[0]   # the step after this one's callback is a grown one

    class Stop(Exception):
        pass

    def callback(rec):
        if rec.step == stop:
            saved.update({k: np.array(v) for k, v in first.checkpoint().items()})
            raise Stop

    saved: dict = {}
    first = adaptive()
    with pytest.raises(Stop):
        first.run(callback)
    resumed = adaptive()
    resumed.restore(saved)
    _forces(resumed)
    assert [r.dt for r in resumed.history] == pytest.approx(
        [r.dt for r in whole.history[stop:]], rel=1e-12)


def test_the_timings_split_the_run_without_counting_twice():
    """Every timed part of a contact run takes time, together less than the run; a part
    timed inside another, which would count twice, is refused."""
    solver = _solver(40, "solver.tol=1e-9")
    t0 = time.perf_counter()
    _forces(solver)
    wall = time.perf_counter() - t0
    assert set(solver.timings) == set(TIMED_PARTS)
    assert all(v > 0 for v in solver.timings.values()), solver.timings
    assert sum(solver.timings.values()) < wall
    with solver._timed("linear"):
        with pytest.raises(RuntimeError, match="count it twice"):
            solver._evaluate(solver.u, solver.t)[1]()


def test_the_free_block_is_gathered_with_a_truthful_sorted_flag():
    """FEM (fixed DOFs eliminated): the free block is K[free][:, free], sorted as its flag
    says. EFG-like (no DOF fixed): it is K itself, not a copy."""
    solver = _solver(4, "solver.tol=1e-9")
    u = np.zeros(solver.ndofs)
    K = solver._evaluate(u, 0.0)[1]()
    free = solver.free
    assert 0 < len(free) < solver.ndofs
    Kf = solver._free_part(K)
    assert abs(Kf - K[free][:, free]).max() == 0.0
    fresh = type(Kf)((Kf.data, Kf.indices, Kf.indptr), shape=Kf.shape)
    assert Kf.has_sorted_indices == fresh.has_sorted_indices
    solver.free = np.arange(solver.ndofs)
    assert solver._free_part(K) is K


@pytest.mark.parametrize("method", ["fem", "efg"])
def test_first_step_starts_from_the_tangent_predictor(method):
    """From rest the first step starts at the elastic response to the load increment:
    under a frictionless plate that is the homogeneous compression (u_z / Z and u_r / R
    the same at every node: the patch test), where starting from u = 0 made the plate's
    whole increment a penetration, also of the outer wall's top, and the first Newton
    iterate pulled that corner inwards. Then one fixed step of 10 % nominal strain, far
    past the yield strain of 0.9 %, converges."""
    from compare.run import build_discretization

    case = load_case(CASE, overrides=["loading.adaptive=false", "loading.steps=10",
                                      "loading.outputs=1"])
    disc = build_discretization(case, build_mesh(case), method)
    solver = Solver(build_problem(case, disc, build_material(case)), solver_settings(case))
    u = disc.displacement_at_nodes(solver._tangent_predictor(0.1))
    X = disc.mesh.nodes
    ez = u[X[:, 1] > 0, 1] / X[X[:, 1] > 0, 1]
    er = u[X[:, 0] > 0, 0] / X[X[:, 0] > 0, 0]
    assert ez.mean() < -0.04 and er.mean() > 0
    # measured 3e-14 (FEM) and 2.6e-4 (EFG: the level of its VCI patch test, 9.8e-6 in u)
    spread = 1e-12 if method == "fem" else 1e-3
    assert np.ptp(ez) <= spread * abs(ez.mean()) and np.ptp(er) <= spread * er.mean()
    assert solver.run()[0] == "finished"


def test_tangent_predictor_sees_the_steps_viscous_term():
    """With stabilization on from the start, the predictor solves the step's linearized
    equations with the viscous term c / dt of the step itself. Here the plate's penalty
    drives the top, so the damped start is within a few per cent of the undamped one
    (measured: u_z at the top -0.9813 against -0.9836 mm); the term at the difference
    step delta instead would have pinned it near rest (-0.0048 mm)."""
    def predicted(*extra):
        case = load_case(CASE, overrides=["loading.adaptive=false", "loading.steps=10",
                                          "loading.outputs=1", *extra])
        solver = Solver(build_problem(case, fem_discretization(build_mesh(case)),
                                      build_material(case)), solver_settings(case))
        return solver._tangent_predictor(0.1)[1::2].min()

    free = predicted()
    damped = predicted("solver.stabilization=0.05", "solver.stabilization_adaptive=false")
    assert free < damped <= 0.95 * free   # u_z: negative, a little smaller with damping


def test_a_material_state_with_more_fields_survives_copies_and_checkpoints():
    """The material contract lets a model carry more internal variables in a
    MaterialState subclass: the solver's copies and its checkpoint/restore keep the
    class and every field. Here the extra field counts the converged steps: every update
    starts from the committed state (count + 1), so after the run it equals the number
    of steps, whatever the iterations, line searches and cut-backs in between."""
    from foamfe.material.base import MaterialState

    @dataclasses.dataclass
    class CountedState(MaterialState):
        count: np.ndarray = None

    class Counting:
        def __init__(self, inner):
            self.inner = inner

        def initial_state(self, n):
            return CountedState(**vars(self.inner.initial_state(n)), count=np.zeros(n))

        def update(self, F, state, tangent=True, dt=None, guess=None):
            upd = self.inner.update(F, state, tangent, dt, guess)
            upd.state = CountedState(**vars(upd.state), count=state.count + 1)
            return upd

        def youngs_modulus(self, rho_rel):
            return self.inner.youngs_modulus(rho_rel)

    case = load_case(Path(__file__).resolve().parents[1] / "cases" / "verify" /
                     "homogeneous_compression.toml")
    disc = fem_discretization(build_mesh(case))
    material = Counting(build_material(case))
    solver = Solver(build_problem(case, disc, material), solver_settings(case))
    status, reason = solver.run()
    assert status == "finished", reason
    assert type(solver.state) is CountedState
    assert np.all(solver.state.count == len(solver.history))
    assert solver.total_iterations > len(solver.history)  # so it does not count iterations
    part = solver.state.take(np.arange(3))
    assert type(part) is CountedState and part.count.shape == (3,)
    fresh = Solver(build_problem(case, disc, material), solver_settings(case))
    fresh.restore(solver.checkpoint())
    assert type(fresh.state) is CountedState
    np.testing.assert_array_equal(fresh.state.count, solver.state.count)


def test_an_inversion_of_both_factors_of_J_is_an_inverted_cell():
    """u_r = -3 R with u_z = 0: det_RZ(F) = F_thth = -2, so J = +4 > 0, yet every cell
    is inverted; the solver says so (it was left to the material's failure)."""
    from foamfe.solver import StepFailed

    solver = _solver(4, "solver.tol=1e-9")
    u = np.zeros(solver.ndofs)
    u[0::2] = -3.0 * solver.problem.disc.mesh.nodes[:, 0]
    with pytest.raises(StepFailed, match="inverted cell"):
        solver._evaluate(u, 0.1)
