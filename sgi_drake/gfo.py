"""Grasping force optimization (GFO) as a Drake ``MathematicalProgram``.

``add_grasp_force_optimization`` adds the GFO to any program (so a planner can add its
own costs and constraints and solve the joint problem); ``GfoSolver`` keeps one program
and updates its coefficients when the contacts move; ``solve_gfo`` is the one-call API.

Every answer called ``optimal`` has passed ``certify`` (primal and dual feasibility and
the duality gap, each ≤ CERTIFY_TOL relative) in the problem scaled to unit load and grasp
size (``Scaling``). A cold solve tries the compiled interior point (``gfo_ipm``) first and
the program (Clarabel) when that does not certify; the Newton polish runs compiled
(``kkt_compiled``) or as the NumPy reference (``kkt.newton_polish``).

Example: add GFO to a program of your own and solve it::

    from pydrake.solvers import MathematicalProgram, Solve
    prog = MathematicalProgram()
    gfo = add_grasp_force_optimization(prog, grasp.G(), grasp.w_ext(), grasp.friction)
    prog.AddLinearConstraint(gfo.forces[0, 2] <= 1.5)   # your own: cap fn of contact 0
    result = Solve(prog)
    f = result.GetSolution(gfo.forces)                  # (nc, 3), [ft1, ft2, fn] in C_i
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import NamedTuple

import numpy as np

from .grasp import Grasp
from .kkt import (
    ACTIVE,
    CHORD_BELOW,
    INACTIVE,
    ZERO_FORCE,
    ActiveSet,
    PolishResult,
    kkt_residual,
    newton_polish,
    relative_residual,
)

# A contact whose force is below this fraction of F is at the cone's apex.
ZERO_FORCE_TOL = 1e-6
# The polished KKT system counts as regular below this condition number.
REGULAR_CONDITION = 1e10
# A polish that reaches this relative KKT residual has found the exact optimum.
POLISHED = 1e-10
# Newton polishes to this relative KKT residual (a few ulps): F* is then exact to ~1e-15,
# which finite differences of re-solved problems (h ~ 1e-6) need.
POLISH_TOL = 1e-15
# A chord polish that ends above this residual is tried again with full Newton.
FULL_NEWTON_ABOVE = 1e-13
# An answer is ``optimal`` only if every part of its certificate is below this (relative).
CERTIFY_TOL = 1e-9


@dataclass
class GfoBindings:
    """What ``add_grasp_force_optimization`` added to the program.

    ``forces``: (nc, 3) decision variables [ft1, ft2, fn] in the contact frames;
    ``force_norm``: the epigraph variable t ≥ √Σ fn²; ``equilibrium``: the binding of
    G f = −w_ext; ``friction_cones``: one Lorentz cone on [μ fn, ft1, ft2] per contact;
    ``force_norm_cone``: the cone [t, fn_1, …]; ``cost``: the linear cost t;
    ``torque_limits``: the binding of −τ_max ≤ T f ≤ τ_max (joint torques, linear in f), or
    None when the program has no torque limits.
    """

    forces: np.ndarray
    force_norm: object
    equilibrium: object
    friction_cones: list
    force_norm_cone: object
    cost: object
    torque_limits: object = None

    def update(self, G: np.ndarray, w_ext: np.ndarray, torque_map=None, torque_limits=None) -> None:
        """Move the contacts: replace G and w_ext in the equilibrium constraint (and, for a
        program with torque limits, the torque map T and the limits τ_max)."""
        self.equilibrium.evaluator().UpdateCoefficients(G, -w_ext)
        if torque_map is not None:
            tau_max = np.asarray(torque_limits, dtype=float)
            self.torque_limits.evaluator().UpdateCoefficients(np.asarray(torque_map, dtype=float),
                                                              -tau_max, tau_max)


def add_grasp_force_optimization(prog, G: np.ndarray, w_ext: np.ndarray, friction,
                                 torque_map=None, torque_limits=None) -> GfoBindings:
    """Add hard-finger GFO (min √Σfn², equilibrium, friction cones) to ``prog``.

    ``G`` (6, 3nc) and ``w_ext`` (6,) as in ``grasp.grasp_matrix`` /
    ``grasp.external_wrench``; ``friction`` one coefficient or one per contact. With
    ``torque_map`` T (k, 3nc), the joint torques τ = T f of the forces (``evaluation.
    torque_map``: Jᵀ R_HO R_OC per contact), and ``torque_limits`` τ_max (k,) [N·m], adds
    ``|τ_j| ≤ τ_max,j``: linear in f, so the program stays an SOCP.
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
    limits = None
    if torque_map is not None:
        tau_max = np.asarray(torque_limits, dtype=float)
        limits = prog.AddLinearConstraint(np.asarray(torque_map, dtype=float), -tau_max, tau_max, flat)
    return GfoBindings(forces, t, equilibrium, cones, norm_cone, cost, limits)


@dataclass
class GfoResult:
    """The optimal grasp forces and multipliers (paper's convention), SI units.

    ``status``: ``optimal``, ``infeasible`` (no forces balance the load) or ``failed``
    (the solver gave up); ``reason`` says why when not optimal. ``forces_local`` (nc, 3)
    [ft1, ft2, fn] in C_i; ``forces_world`` (nc, 3) the same forces in the grasp's frame;
    ``lam`` (6,) and ``mu`` (nc,) the multipliers of L = F + λᵀ(G f + w_ext) + Σ μ_i g_i;
    ``contacts`` the state of each contact; ``kkt_residual`` the relative KKT residual
    after the Newton polish; ``kkt_condition`` the reduced KKT matrix's condition number
    (inf when the answer is the solver's own, unpolished point); ``certificate`` the
    optimality certificate (``certify``) that every ``optimal`` answer passed.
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
    certificate: Certificate | None = None
    # With joint torque limits (``gfo_torque``): the signed multipliers ξ (k,) of the torque
    # rows (ξ_j > 0 where τ_j = +τ_max,j, < 0 where τ_j = −τ_max,j, 0 where inactive) and the
    # indices of the active rows.
    torque_multipliers: np.ndarray = field(default_factory=lambda: np.zeros(0))
    torque_active: tuple = ()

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
            "certificate": self.certificate.to_json(),
            **({"torque_multipliers": self.torque_multipliers.tolist(),
                "torque_active": list(self.torque_active)} if self.torque_multipliers.size else {}),
        }


def world_forces(G: np.ndarray, f3: np.ndarray) -> np.ndarray:
    """The contact forces f3 (nc, 3, in C_i) in O: G's force rows hold the contact frames, so
    R_OC,i f_i."""
    return np.einsum("jik,ik->ij", G[:3].reshape(3, -1, 3), f3)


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


@dataclass(slots=True)  # (not frozen: a frozen dataclass costs ~1 µs to build, per solve)
class Certificate:
    """How far a primal-dual point (f, λ, μ) is from optimal, each part relative.

    ``equilibrium`` ‖G f + w_ext‖∞ / ‖w_ext‖∞; ``cone`` max_i (‖ft_i‖ − μ fn_i)⁺ / F;
    ``dual`` the dual infeasibility max(‖(Gᵀλ)_t,i‖ − μ_i, −μ_i, ‖(Gᵀλ)_n − μ·μ_i‖₂ − 1);
    ``gap`` ``|F − λᵀw_ext| / F``, the duality gap (the dual function is λᵀw_ext on the
    dual feasible set, so F* ≥ λᵀw_ext). All four ≤ ``CERTIFY_TOL`` prove that F is
    within about that fraction of the optimum, whatever the active set.
    Computed in the scaled problem (forces by the load, lengths by the grasp's size).
    """

    equilibrium: float
    cone: float
    dual: float
    gap: float

    @property
    def worst(self) -> float:
        return max(self.equilibrium, self.cone, self.dual, self.gap)

    @property
    def ok(self) -> bool:
        return bool(self.worst <= CERTIFY_TOL)

    def reason(self) -> str:
        parts = {"equilibrium": self.equilibrium, "friction cone": self.cone,
                 "dual feasibility": self.dual, "duality gap": self.gap}
        name, value = max(parts.items(), key=lambda kv: kv[1])
        return f"{name} violated by {value:.2g} (relative; certificate tolerance {CERTIFY_TOL:g})"

    def to_json(self) -> dict:
        return {"equilibrium": self.equilibrium, "cone": self.cone, "dual": self.dual, "gap": self.gap}


def certify(f, lam, mu, G, w_ext, friction) -> Certificate:
    """The optimality certificate of (f (nc, 3) or (3nc,), λ (6,), μ (nc,)) for the GFO
    with grasp matrix ``G`` and load ``w_ext``: primal and dual feasibility and the gap."""
    f3 = np.reshape(f, (-1, 3))
    F = float(np.sqrt(f3[:, 2] @ f3[:, 2]))
    w_scale = float(np.abs(w_ext).max())
    if not (np.all(np.isfinite(f3)) and np.all(np.isfinite(lam)) and np.all(np.isfinite(mu))) or F <= 0:
        inf = float("inf")
        return Certificate(inf, inf, inf, inf)
    equilibrium = float(np.abs(G @ f3.reshape(-1) + w_ext).max()) / w_scale
    cone = float(max(0.0, (np.sqrt(np.sum(f3[:, :2] ** 2, axis=1)) - friction * f3[:, 2]).max())) / F
    c = (G.T @ lam).reshape(-1, 3)
    dual = max(float((np.sqrt(np.sum(c[:, :2] ** 2, axis=1)) - mu).max()), float((-mu).max()),
               float(np.linalg.norm(c[:, 2] - friction * mu)) - 1.0, 0.0)
    gap = abs(F - float(lam @ w_ext)) / F
    return Certificate(equilibrium, cone, dual, gap)


class Scaling:
    """Units for the solver: forces by the load ``force`` [N], lengths by the grasp's
    size ``length`` [m] (the farthest contact from the centre of mass).

    The scaled problem is G' = D G, w' = D w / force with D = diag(1, 1, 1, 1/L, 1/L, 1/L);
    its solution maps back as f = force·f', λ = D λ', μ = μ'. Interior-point tolerances are
    absolute, so without this a 1e-30 kg or a 1e12 kg grasp gets a wrong answer.
    """

    __slots__ = ("force", "length")

    def __init__(self, force: float, length: float):
        self.force, self.length = float(force), float(length)

    @property
    def D(self) -> np.ndarray:
        inverse = 1.0 / self.length
        return np.array([1.0, 1.0, 1.0, inverse, inverse, inverse])

    def __repr__(self) -> str:
        return f"Scaling(force={self.force!r}, length={self.length!r})"

    @classmethod
    def of(cls, G: np.ndarray, w_ext: np.ndarray) -> Scaling:
        # The torque block of contact i is [p_i]× R_i, whose Frobenius norm is √2 ‖p_i‖.
        blocks = G[3:].reshape(3, -1, 3)
        length = float(np.sqrt(np.max(np.sum(blocks**2, axis=(0, 2))) / 2.0))
        if not length > 0 or not np.isfinite(length):
            length = 1.0
        force = max(float(np.linalg.norm(w_ext[:3])), float(np.linalg.norm(w_ext[3:])) / length)
        return cls(force, length)

    def problem(self, G: np.ndarray, w_ext: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        D = self.D
        return G * D[:, None], w_ext * D / self.force


class _Attempt(NamedTuple):
    """One Newton polish on an active set: its result, μ with the apex duals, the states the
    sign checks would correct it to (None: none needed), its certificate, its states."""

    res: PolishResult
    mu: np.ndarray
    corrected: list[str] | None
    certificate: Certificate
    states: tuple | list


class GfoSolver:
    """GFO for a fixed number of contacts and friction: one program, many solves.

    ``solve(G, w_ext)`` scales the problem, updates the equilibrium coefficients, solves
    (Clarabel by default), reads the duals, classifies the contacts, polishes by Newton and
    certifies the answer (``certify``) before calling it ``optimal``. The Newton polish,
    its sign checks and the certificate run compiled (``kkt_compiled``) unless
    ``compiled=False``, which runs the NumPy reference (``kkt.newton_polish``) instead.
    A cold solve first tries the compiled interior point (``gfo_ipm``, ``fast=True``);
    only a point that does not certify goes to the program's solver.
    """

    def __init__(self, num_contacts: int, friction, solver=None, compiled: bool = True,
                 fast: bool = True):
        from pydrake.solvers import ClarabelSolver, MathematicalProgram

        self.num_contacts = num_contacts
        self.friction = np.broadcast_to(np.asarray(friction, dtype=float), (num_contacts,)).copy()
        self.prog = MathematicalProgram()
        G0 = np.zeros((6, 3 * num_contacts))
        self.bindings = add_grasp_force_optimization(self.prog, G0, np.zeros(6), self.friction)
        self.solver = solver or ClarabelSolver()
        self.solver_name = self.solver.solver_id().name()
        self.compiled = compiled
        self.fast = fast and compiled
        if compiled:
            from . import gfo_ipm, kkt_compiled

            self._kernels = kkt_compiled
            self._ipm = gfo_ipm.ipm_solve
            self._codes: dict = {}  # state names → kernel codes

    def solve(self, G: np.ndarray, w_ext: np.ndarray, warm: GfoResult | None = None) -> GfoResult:
        """Solve the GFO for grasp matrix ``G`` and load ``w_ext`` (object frame, SI).

        With ``warm``, a nearby optimum (say, SGI's previous step), Newton on its active
        set is tried first; its answer is kept only if it satisfies every KKT condition
        (stationarity to POLISHED, the signs of μ, the cones, the apex duals) and the
        certificate, which for this convex program makes it the optimum. Otherwise
        Clarabel solves it. Every ``optimal`` answer carries a passing ``certificate``.
        """
        G = np.asarray(G, dtype=float)
        w_ext = np.asarray(w_ext, dtype=float)
        if G.shape != (6, 3 * self.num_contacts) or w_ext.shape != (6,):
            raise ValueError(f"G must be (6, {3 * self.num_contacts}) and w_ext (6,), "
                             f"got {G.shape} and {w_ext.shape}")
        if self.compiled and warm is not None and warm.optimal:
            result = self._compiled_warm_solve(G, w_ext, warm)
            if result is not None:
                return result
            warm = None  # (the cold path below, as when the warm attempt fails)
        if self.compiled:
            Gs, ws, force, length = self._kernels.scaled_problem(G, w_ext)
            scaling = Scaling(force, length)
        else:
            scaling = Scaling.of(G, w_ext) if np.all(np.isfinite(G)) else Scaling(np.nan, 1.0)
            Gs, ws = scaling.problem(G, w_ext)
        if not math.isfinite(scaling.force):
            return GfoResult("failed", "G or w_ext has a non-finite entry", solver=self.solver_name)
        if not scaling.force > 0:
            return GfoResult("failed", "the load w_ext is zero: F* = 0 and λ is undefined",
                             solver=self.solver_name)
        self._scaling = scaling
        if warm is not None and warm.optimal:
            result = self._warm_solve(Gs, ws, warm)
            if result is not None:
                return result
        return self._cold_solve(Gs, ws)

    def _newton(self, f, lam, mu, G, w_ext, states, max_iterations: int = 12,
                chord: bool = True) -> _Attempt:
        """Newton on the active set ``states``, then its sign checks and certificate."""
        if self.compiled:
            k = self._kernels
            key = tuple(states)
            codes = self._codes.get(key)
            if codes is None:
                codes = self._codes[key] = k.codes(states)
            f, lam, mu, residual, iterations, condition, mu_out, new, changed, cert = k.polish_and_check(
                np.ascontiguousarray(f, dtype=float).reshape(-1), np.asarray(lam, dtype=float),
                np.asarray(mu, dtype=float), G, w_ext, self.friction, codes, POLISH_TOL, max_iterations,
                chord, CHORD_BELOW, 1e-9)
            res = PolishResult(f, lam, mu, residual, iterations, condition)
            return _Attempt(res, mu_out, (list(k.names(new)) if changed else None),
                            Certificate(*cert.tolist()), states)
        res = newton_polish(np.reshape(f, -1), lam, mu, G, w_ext, self.friction, ActiveSet(tuple(states)),
                            tol=POLISH_TOL, max_iterations=max_iterations, chord=chord)
        corrected = _check_active_set(res, G, self.friction, states, 1e-9)
        mu_out = res.mu.copy()
        for i, state in enumerate(states):
            if state == ZERO_FORCE:
                mu_out[i] = zero_force_multipliers(G, res.lam, self.friction, i)[0]
        return _Attempt(res, mu_out, corrected, certify(res.f, res.lam, mu_out, G, w_ext, self.friction),
                        states)

    def _warm_solve(self, G, w_ext, warm: GfoResult) -> GfoResult | None:
        """Newton from ``warm`` (SI units; G and w_ext scaled) on its active set."""
        states = warm.contacts
        scaling = self._scaling
        lam = warm.lam.copy()
        lam[3:] *= scaling.length  # λ' = D⁻¹ λ
        attempt = self._newton(warm.forces_local / scaling.force, lam, warm.mu, G, w_ext, states,
                               max_iterations=5, chord=False)
        if attempt.res.residual > POLISHED or attempt.corrected is not None or not attempt.certificate.ok:
            return None
        return self._certified(attempt, G, "warm Newton")

    def _compiled_warm_solve(self, G, w_ext, warm: GfoResult) -> GfoResult | None:
        """``_warm_solve`` as one compiled call (``kkt_compiled.warm_newton``: the scaling,
        Newton with its checks and the SI results; the same arithmetic), or None."""
        key = tuple(warm.contacts)
        codes = self._codes.get(key)
        if codes is None:
            codes = self._codes[key] = self._kernels.codes(key)
        f3, forces_world, lam, mu, info = self._kernels.warm_newton(
            G, w_ext, np.ascontiguousarray(warm.forces_local, dtype=float).reshape(-1),
            np.asarray(warm.lam, dtype=float), np.asarray(warm.mu, dtype=float), self.friction, codes,
            POLISH_TOL, 5, False, CHORD_BELOW, 1e-9)
        residual, iterations, condition, changed, *parts, F, scaled = info.tolist()
        certificate = Certificate(*parts)
        if not scaled or residual > POLISHED or changed or not certificate.ok:
            return None
        return GfoResult(status="optimal", F=F, forces_local=f3, forces_world=forces_world, lam=lam, mu=mu,
                         contacts=key, kkt_residual=residual,
                         kkt_condition=condition, solver="warm Newton", polish_iterations=int(iterations),
                         certificate=certificate)

    def _cold_solve(self, G: np.ndarray, w_ext: np.ndarray, options=None) -> GfoResult:
        if self.fast and options is None:
            f, lam, mu, _, _ = self._ipm(G, w_ext, self.friction)
            if np.isfinite(f.sum() + lam.sum() + mu.sum()):
                result = self._polish(f.reshape(-1, 3), lam, mu, G, w_ext, "interior point")
                if result.optimal:
                    return result
        return self._program_solve(G, w_ext, options)

    def _program_solve(self, G: np.ndarray, w_ext: np.ndarray, options=None) -> GfoResult:
        """The MathematicalProgram's solve (Clarabel), polished and certified."""
        from pydrake.solvers import SolutionResult

        b = self.bindings
        b.update(G, w_ext)
        result = self.solver.Solve(self.prog, None, options)
        code = result.get_solution_result()
        if code in (SolutionResult.kInfeasibleConstraints, SolutionResult.kInfeasibleOrUnbounded):
            return GfoResult(
                "infeasible",
                "no contact forces inside the friction cones balance the load "
                "(the grasp is not force closure for this wrench)",
                solver=self.solver_name,
            )
        if not result.is_success():
            if options is None:
                return self._tight_solve(G, w_ext, f"{self.solver_name} returned {code.name}")
            return GfoResult("failed", f"{self.solver_name} returned {code.name}", solver=self.solver_name)
        f = result.GetSolution(b.forces)
        lam = -result.GetDualSolution(b.equilibrium)
        polished = self._polish(f, lam, cone_multipliers(f, lam, G, self.friction), G, w_ext)
        if polished.optimal:
            return polished
        # The solver's own point, with its cone duals, if it certifies.
        mu = np.array([result.GetDualSolution(c)[0] for c in b.friction_cones])
        own = self._own_point(f, lam, mu, G, w_ext, polished)
        if own.optimal or options is not None:
            return own
        return self._tight_solve(G, w_ext, own.reason)

    def _tight_solve(self, G, w_ext, why: str) -> GfoResult:
        """Solve again at the solver's tightest tolerances (Clarabel only)."""
        if self.solver_name != "Clarabel":
            return GfoResult("failed", why, solver=self.solver_name)
        from pydrake.solvers import SolverOptions

        options = SolverOptions()
        for name in ("tol_gap_abs", "tol_gap_rel", "tol_feas", "tol_ktratio"):
            options.SetOption(self.solver.solver_id(), name, 1e-12)
        options.SetOption(self.solver.solver_id(), "max_iter", 400)
        result = self._program_solve(G, w_ext, options)
        if not result.optimal and result.status == "failed":
            result = replace(result, reason=f"{why}; at tolerance 1e-12: {result.reason}")
        return result

    def _own_point(self, f, lam, mu, G, w_ext, polished: GfoResult) -> GfoResult:
        certificate = certify(f, lam, mu, G, w_ext, self.friction)
        if not certificate.ok:
            return GfoResult("failed", f"no point certified optimal: the Newton polish: {polished.reason}; "
                             f"the solver's own point: {certificate.reason()}", solver=self.solver_name)
        f3 = np.reshape(f, (-1, 3))
        active_set = ActiveSet(tuple(classify_contacts(f3, mu, self.friction)))
        f_fixed = np.where(np.repeat(active_set.loaded, 3), f3.reshape(-1), 0.0)
        r = kkt_residual(f_fixed, lam, mu * active_set.active, G, w_ext, self.friction, active_set)
        res = PolishResult(f3.reshape(-1), lam, mu, relative_residual(r, active_set, w_ext), 0, float("inf"))
        return self._certified(_Attempt(res, mu, None, certificate, active_set.states), G, self.solver_name)

    def _polish(self, f, lam, mu, G, w_ext, solver: str | None = None) -> GfoResult:
        """Newton from the solver's point on the guessed active set, corrected up to
        three times by the sign checks; weakly loaded contacts tried at the apex."""
        if self.compiled:
            k = self._kernels
            states = list(k.names(k.classify(np.reshape(f, -1), mu, self.friction, ZERO_FORCE_TOL)))
        else:
            states = classify_contacts(f, mu, self.friction)
        best = None
        for _ in range(4):
            attempt = self._newton(f, lam, mu, G, w_ext, states)
            if best is None or attempt.res.residual < best.res.residual or attempt.corrected is None:
                best = attempt
            if attempt.corrected is None:
                break
            states = attempt.corrected
        if best.res.residual > POLISHED:
            best = self._try_apex(f, lam, mu, G, w_ext, best)
        if best.res.residual > FULL_NEWTON_ABOVE:
            # Chord steps (K factored once) converge only linearly from a start far from the
            # optimum, as the interior point's answer is when a contact is near its cone's
            # apex (2.6e-7 after 12 steps at the Shadow cylinder's grasp): full Newton there.
            attempt = self._newton(f, lam, mu, G, w_ext, list(best.states), chord=False)
            if attempt.res.residual < best.res.residual and attempt.corrected is None:
                best = attempt
        solver = solver or self.solver_name
        if not best.certificate.ok:
            return GfoResult("failed", f"the polished point is not optimal: {best.certificate.reason()}",
                             solver=solver)
        return self._certified(best, G, solver)

    def _try_apex(self, f, lam, mu, G, w_ext, best):
        """When the polish fails, weakly loaded contacts (‖f_i‖ < 1e-3·F) may be at the
        apex: fix them at zero force one by one, weakest first, and keep what polishes."""
        f3 = np.reshape(f, (-1, 3))
        ratio = np.linalg.norm(f3, axis=1) / np.linalg.norm(f3[:, 2])
        states = list(best.states)
        for i in np.argsort(ratio):
            if ratio[i] >= 1e-3 or states[i] == ZERO_FORCE:
                continue
            states[i] = ZERO_FORCE
            attempt = self._newton(f, lam, mu, G, w_ext, list(states))
            if attempt.res.residual < best.res.residual and attempt.corrected is None:
                best = attempt
                if attempt.res.residual <= POLISHED:
                    break
        return best

    def _certified(self, attempt: _Attempt, G, solver) -> GfoResult:
        """The certified point of the scaled problem as a result in SI units."""
        res, mu, states, certificate = attempt.res, attempt.mu, attempt.states, attempt.certificate
        force, length = self._scaling.force, self._scaling.length
        if self.compiled:
            f3, forces_world, lam, F = self._kernels.unscale(G, res.f, res.lam, force, length)
        else:
            f3 = np.reshape(res.f, (-1, 3)) * force
            forces_world = world_forces(G, f3)
            lam = res.lam.copy()
            lam[3:] /= length
            F = np.sqrt(f3[:, 2] @ f3[:, 2])
        return GfoResult(
            status="optimal",
            F=float(F),
            forces_local=f3,
            forces_world=forces_world,
            lam=lam,
            mu=mu,
            contacts=states if isinstance(states, tuple) else tuple(states),
            kkt_residual=float(res.residual),
            kkt_condition=float(res.condition),
            solver=solver,
            polish_iterations=int(res.iterations),
            certificate=certificate,
        )


def solve_gfo(grasp: Grasp, solver: GfoSolver | None = None) -> GfoResult:
    """Solve the GFO of ``grasp`` (reusing ``solver`` when given)."""
    solver = solver or GfoSolver(grasp.num_contacts, grasp.friction)
    return solver.solve(grasp.G(), grasp.w_ext())
