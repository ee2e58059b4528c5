"""Grasping force optimization (GFO) as a Drake ``MathematicalProgram``.

``add_grasp_force_optimization`` adds the GFO to any program (so a planner can add its
own costs and constraints and solve the joint problem); ``GfoSolver`` keeps one program
and updates its coefficients when the contacts move; ``solve_gfo`` is the one-call API.

Example: add GFO to a program of your own and solve it::

    from pydrake.solvers import MathematicalProgram, Solve
    prog = MathematicalProgram()
    gfo = add_grasp_force_optimization(prog, grasp.G(), grasp.w_ext(), grasp.friction)
    prog.AddLinearConstraint(gfo.forces[0, 2] <= 1.5)   # your own: cap fn of contact 0
    result = Solve(prog)
    f = result.GetSolution(gfo.forces)                  # (nc, 3), [ft1, ft2, fn] in C_i
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .grasp import Grasp
from .kkt import ACTIVE, INACTIVE, ZERO_FORCE, ActiveSet, newton_polish

# A contact whose force is below this fraction of F is at the cone's apex.
ZERO_FORCE_TOL = 1e-6
# The polished KKT system counts as regular below this condition number.
REGULAR_CONDITION = 1e10
# A polish that reaches this relative KKT residual has found the exact optimum.
POLISHED = 1e-10


@dataclass
class GfoBindings:
    """What ``add_grasp_force_optimization`` added to the program.

    ``forces``: (nc, 3) decision variables [ft1, ft2, fn] in the contact frames;
    ``force_norm``: the epigraph variable t ≥ √Σ fn²; ``equilibrium``: the binding of
    G f = −w_ext; ``friction_cones``: one Lorentz cone on [μ fn, ft1, ft2] per contact;
    ``force_norm_cone``: the cone [t, fn_1, …]; ``cost``: the linear cost t.
    """

    forces: np.ndarray
    force_norm: object
    equilibrium: object
    friction_cones: list
    force_norm_cone: object
    cost: object

    def update(self, G: np.ndarray, w_ext: np.ndarray) -> None:
        """Move the contacts: replace G and w_ext in the equilibrium constraint."""
        self.equilibrium.evaluator().UpdateCoefficients(G, -w_ext)


def add_grasp_force_optimization(prog, G: np.ndarray, w_ext: np.ndarray, friction) -> GfoBindings:
    """Add hard-finger GFO (min √Σfn², equilibrium, friction cones) to ``prog``.

    ``G`` (6, 3nc) and ``w_ext`` (6,) as in ``grasp.grasp_matrix`` /
    ``grasp.external_wrench``; ``friction`` one coefficient or one per contact.
    """
    nc = G.shape[1] // 3
    friction = np.broadcast_to(np.asarray(friction, dtype=float), (nc,))
    forces = prog.NewContinuousVariables(nc, 3, "f")
    t = prog.NewContinuousVariables(1, "F")[0]
    flat = forces.reshape(-1)
    equilibrium = prog.AddLinearEqualityConstraint(G, -np.asarray(w_ext, dtype=float), flat)
    cones = []
    for i in range(nc):
        # z = A [ft1, ft2, fn] = [μ fn, ft1, ft2] must lie in the Lorentz cone.
        A = np.array([[0.0, 0.0, friction[i]], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
        cones.append(prog.AddLorentzConeConstraint(A, np.zeros(3), forces[i]))
    A_norm = np.eye(nc + 1)
    norm_cone = prog.AddLorentzConeConstraint(A_norm, np.zeros(nc + 1), np.hstack([[t], forces[:, 2]]))
    cost = prog.AddLinearCost([1.0], 0.0, [t])
    return GfoBindings(forces, t, equilibrium, cones, norm_cone, cost)


@dataclass
class GfoResult:
    """The optimal grasp forces and multipliers (paper's convention), SI units.

    ``status``: ``optimal``, ``infeasible`` (no forces balance the load) or ``failed``
    (the solver gave up); ``reason`` says why when not optimal. ``forces_local`` (nc, 3)
    [ft1, ft2, fn] in C_i; ``forces_world`` (nc, 3) the same forces in the grasp's frame;
    ``lam`` (6,) and ``mu`` (nc,) the multipliers of L = F + λᵀ(G f + w_ext) + Σ μ_i g_i;
    ``contacts`` the state of each contact; ``kkt_residual`` the relative KKT residual
    after the Newton polish; ``kkt_condition`` the reduced KKT matrix's condition number.
    """

    status: str
    reason: str = ""
    F: float = float("nan")
    forces_local: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    forces_world: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    lam: np.ndarray = field(default_factory=lambda: np.zeros(6))
    mu: np.ndarray = field(default_factory=lambda: np.zeros(0))
    contacts: tuple[str, ...] = ()
    kkt_residual: float = float("nan")
    kkt_condition: float = float("nan")
    solver: str = ""
    polish_iterations: int = 0

    @property
    def optimal(self) -> bool:
        return self.status == "optimal"

    @property
    def active_set(self) -> ActiveSet:
        return ActiveSet(self.contacts)

    @property
    def polished(self) -> bool:
        """True when the Newton polish reached the exact optimum (residual ≤ POLISHED)."""
        return self.kkt_residual <= POLISHED

    @property
    def kkt_regular(self) -> bool:
        return self.kkt_condition < REGULAR_CONDITION

    def to_json(self) -> dict:
        if not self.optimal:
            return {"status": self.status, "reason": self.reason}
        return {
            "status": "optimal",
            "F": self.F,
            "forces_world": self.forces_world.tolist(),
            "forces_local": self.forces_local.tolist(),
            "lambda": self.lam.tolist(),
            "mu": self.mu.tolist(),
            "contacts": list(self.contacts),
            "kkt_residual": self.kkt_residual,
            "kkt_regular": self.kkt_regular,
        }


def classify_contacts(f: np.ndarray, mu: np.ndarray, friction: np.ndarray) -> list[str]:
    """Guess each contact's state from an interior-point solution (f (nc, 3), μ (nc,)).

    Zero force: ‖f_i‖ ≤ ZERO_FORCE_TOL·F. Otherwise active when μ_i·F exceeds the cone
    slack μ fn_i − ‖ft_i‖ (both are small and complementary near the optimum).
    """
    norms = np.sqrt(np.sum(f * f, axis=1))
    F = np.sqrt(f[:, 2] @ f[:, 2])
    slack = friction * f[:, 2] - np.sqrt(np.sum(f[:, :2] ** 2, axis=1))
    states = np.where(mu * F > slack, ACTIVE, INACTIVE).astype(object)
    states[norms <= ZERO_FORCE_TOL * F] = ZERO_FORCE
    return [str(s) for s in states]


def cone_multipliers(f: np.ndarray, lam: np.ndarray, G: np.ndarray, friction) -> np.ndarray:
    """μ_i from the normal row of stationarity: fn_i/F + (G_iᵀλ)_n − μ_i μ = 0.

    It equals the solver's Lorentz-cone dual y0 at the optimum (and is 0 for an
    inactive cone) but costs one matrix product instead of nc dual look-ups.
    """
    f3 = np.reshape(f, (-1, 3))
    return (f3[:, 2] / np.linalg.norm(f3[:, 2]) + (G.T @ lam)[2::3]) / friction


def zero_force_multipliers(G, lam, friction, i) -> np.ndarray:
    """The cone dual y = [y0, y1, y2] of a contact at the apex, from Aᵀ y = G_iᵀ λ."""
    g = G[:, 3 * i : 3 * i + 3].T @ lam
    return np.array([g[2] / friction[i], g[0], g[1]])


def _check_active_set(res, G, friction, states, tol) -> list[str] | None:
    """A corrected active set if the polished point breaks a KKT sign condition."""
    f3 = res.f.reshape(-1, 3)
    F = np.linalg.norm(f3[:, 2])
    new = list(states)
    for i, state in enumerate(states):
        if state == ACTIVE and res.mu[i] < -tol:
            new[i] = INACTIVE
        elif state == INACTIVE and np.linalg.norm(f3[i, :2]) - friction[i] * f3[i, 2] > tol * F:
            new[i] = ACTIVE
        elif state == ZERO_FORCE:
            y = zero_force_multipliers(G, res.lam, friction, i)
            if y[0] < np.linalg.norm(y[1:]) - tol * max(1.0, abs(y[0])):
                new[i] = ACTIVE
    return None if new == list(states) else new


class GfoSolver:
    """GFO for a fixed number of contacts and friction: one program, many solves.

    ``solve(G, w_ext)`` updates the equilibrium coefficients, solves (Clarabel by
    default), reads the duals, classifies the contacts and polishes by Newton.
    """

    def __init__(self, num_contacts: int, friction, solver=None):
        from pydrake.solvers import ClarabelSolver, MathematicalProgram

        self.num_contacts = num_contacts
        self.friction = np.broadcast_to(np.asarray(friction, dtype=float), (num_contacts,)).copy()
        self.prog = MathematicalProgram()
        G0 = np.zeros((6, 3 * num_contacts))
        self.bindings = add_grasp_force_optimization(self.prog, G0, np.zeros(6), self.friction)
        self.solver = solver or ClarabelSolver()
        self.solver_name = self.solver.solver_id().name()

    def solve(self, G: np.ndarray, w_ext: np.ndarray, warm: GfoResult | None = None) -> GfoResult:
        """Solve the GFO for grasp matrix ``G`` and load ``w_ext`` (object frame).

        With ``warm``, a nearby optimum (say, SGI's previous step), Newton on its active
        set is tried first; its answer is kept only if it satisfies every KKT condition
        (stationarity to POLISHED, the signs of μ, the cones, the apex duals), which for
        this convex program makes it the optimum. Otherwise Clarabel solves it.
        """
        if warm is not None and warm.optimal:
            result = self._warm_solve(G, w_ext, warm)
            if result is not None:
                return result
        return self._cold_solve(G, w_ext)

    def _warm_solve(self, G, w_ext, warm: GfoResult) -> GfoResult | None:
        active_set = warm.active_set
        res = newton_polish(warm.forces_local.reshape(-1), warm.lam, warm.mu, G, w_ext, self.friction,
                            active_set, max_iterations=5, chord=False)
        if res.residual > POLISHED or _check_active_set(res, G, self.friction, active_set.states, 1e-9):
            return None
        return self._result(res, active_set, G, warm=True)

    def _cold_solve(self, G: np.ndarray, w_ext: np.ndarray) -> GfoResult:
        from pydrake.solvers import SolutionResult

        b = self.bindings
        b.update(G, w_ext)
        result = self.solver.Solve(self.prog)
        code = result.get_solution_result()
        if code in (SolutionResult.kInfeasibleConstraints, SolutionResult.kInfeasibleOrUnbounded):
            return GfoResult(
                "infeasible",
                "no contact forces inside the friction cones balance the load "
                "(the grasp is not force closure for this wrench)",
                solver=self.solver_name,
            )
        if not result.is_success():
            return GfoResult("failed", f"{self.solver_name} returned {code.name}", solver=self.solver_name)
        f = result.GetSolution(b.forces)
        lam = -result.GetDualSolution(b.equilibrium)
        return self._polish(f, lam, cone_multipliers(f, lam, G, self.friction), G, w_ext)

    def _polish(self, f, lam, mu, G, w_ext) -> GfoResult:
        friction = self.friction
        states = classify_contacts(f, mu, friction)
        best = None
        for _ in range(4):
            active_set = ActiveSet(tuple(states))
            res = newton_polish(f.reshape(-1), lam, mu, G, w_ext, friction, active_set)
            if best is None or res.residual < best[0].residual:
                best = (res, active_set)
            corrected = _check_active_set(res, G, friction, states, 1e-9)
            if corrected is None:
                best = (res, active_set)
                break
            states = corrected
        if best[0].residual > POLISHED:
            best = self._try_apex(f, lam, mu, G, w_ext, best)
        res, active_set = best
        return self._result(res, active_set, G)

    def _result(self, res, active_set, G, warm: bool = False) -> GfoResult:
        friction = self.friction
        f3 = res.f.reshape(-1, 3)
        mu_out = res.mu.copy()
        for i, state in enumerate(active_set.states):
            if state == ZERO_FORCE:
                mu_out[i] = zero_force_multipliers(G, res.lam, friction, i)[0]
        # G's force rows hold the contact frames: R_OC,i f_i is the force in O.
        forces_world = np.einsum("jik,ik->ij", G[:3].reshape(3, -1, 3), f3)
        return GfoResult(
            status="optimal",
            F=float(np.linalg.norm(f3[:, 2])),
            forces_local=f3,
            forces_world=forces_world,
            lam=res.lam,
            mu=mu_out,
            contacts=active_set.states,
            kkt_residual=res.residual,
            kkt_condition=res.condition,
            solver="warm Newton" if warm else self.solver_name,
            polish_iterations=res.iterations,
        )

    def _try_apex(self, f, lam, mu, G, w_ext, best):
        """When the polish fails, weakly loaded contacts (‖f_i‖ < 1e-3·F) may be at the
        apex: fix them at zero force one by one, weakest first, and keep what polishes."""
        f3 = np.reshape(f, (-1, 3))
        ratio = np.linalg.norm(f3, axis=1) / np.linalg.norm(f3[:, 2])
        states = list(best[1].states)
        for i in np.argsort(ratio):
            if ratio[i] >= 1e-3 or states[i] == ZERO_FORCE:
                continue
            states[i] = ZERO_FORCE
            active_set = ActiveSet(tuple(states))
            res = newton_polish(f.reshape(-1), lam, mu, G, w_ext, self.friction, active_set)
            if (res.residual < best[0].residual
                    and _check_active_set(res, G, self.friction, states, 1e-9) is None):
                best = (res, active_set)
                if res.residual <= POLISHED:
                    break
        return best


def solve_gfo(grasp: Grasp, solver: GfoSolver | None = None) -> GfoResult:
    """Solve the GFO of ``grasp`` (reusing ``solver`` when given)."""
    solver = solver or GfoSolver(grasp.num_contacts, grasp.friction)
    return solver.solve(grasp.G(), grasp.w_ext())
