"""The Sequential Grasp Improvement loop (paper Alg. 1 and 2).

``paper`` mode is Alg. 1: after the initial GFO the optimal state var = (f*, λ*, μ*, z*)
is only propagated, var ← var + D·dp, with dp_i = −ε_i·sign(∂z/∂p_i) (Alg. 2). Where the
paper is not explicit it reads it so (``Sgi.paper_epsilon``): ε makes every contact and the
wrist move about PAPER_STEP_M a step and no joint more than PAPER_JOINT_FRACTION of its
range; parameters that would push a joint past its limit are held rather than ending the
run; it stops when progress stalls (the true z has not fallen by δ over
PAPER_STALL_ITERATIONS steps), the predicted decrease is below δ, or a collision is
detected. ``corrected`` mode (the default) takes the same sensitivity-
driven direction but re-solves the optimal state at every step (warm-started IK, reused
GFO program, Newton-polished KKT), halves the step until the true z decreases, and
shortens steps that would leave the joint limits (with margin) or collide.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

from .collision import SGI_QUERY_DISTANCE
from .evaluation import Evaluation, GfoInfeasibleError, rpy_matrix, split_parameters
from .hands.kinematics import IkError
from .objects.charts import ChartError
from .sensitivities import sensitivity_at

MODES = ("paper", "corrected")
# surface_edge (#15): a contact's next step leaves its chart, where the surface stops being a
# height field over the tangent plane (an edge such as a cylinder's rim).
TERMINATIONS = ("converged", "joint_limit", "collision", "ik_failure", "solver_failure", "max_iterations",
                "surface_edge")
# corrected mode: halvings of the step before giving up, and the Armijo constant.
MAX_HALVINGS = 6
# corrected mode: how often a blocked direction may hold more of its parameters.
MAX_MASKINGS = 8
ARMIJO = 1e-4
QUERY_DISTANCE = SGI_QUERY_DISTANCE  # m: the clearance checks' query distance
# paper mode's perturbation (see ``Sgi.paper_epsilon``): each contact and the wrist move by
# about PAPER_STEP_M a step, and no joint by more than PAPER_JOINT_FRACTION of its range;
# the run stops when the true z has not fallen by δ over PAPER_STALL_ITERATIONS steps.
PAPER_STEP_M = 1e-4
PAPER_JOINT_FRACTION = 0.01
PAPER_STALL_ITERATIONS = 20


PAPER_TORQUE_LIMITS = ("paper mode propagates the GFO state of the paper's problem, which has no torque "
                       "limits: run a scenario with torque_limits: true in corrected mode")


@dataclass
class IterationRecord:
    """One SGI iteration (SI units, radians). ``z``, ``F``, the forces and multipliers are
    the state in use (propagated in paper mode); ``z_true`` is z re-solved at p."""

    iteration: int
    p: np.ndarray
    q: np.ndarray
    forces: np.ndarray
    lam: np.ndarray
    mu: np.ndarray
    z: float
    F: float
    inv_manipulability: float
    joint_limit_measure: float
    z_true: float
    step: np.ndarray
    dz_predicted: float
    dz_realised: float
    equilibrium_residual: float
    min_joint_margin: float
    min_collision_distance: float
    wall_time_s: float
    contact_points: np.ndarray | None = None  # (5, 3) in O [m]


@dataclass
class SgiResult:
    scenario: str
    mode: str
    termination: str
    records: list[IterationRecord]
    initial: Evaluation
    final: Evaluation
    wall_time_s: float
    detail: str = ""
    min_joint_margin: float = float("inf")
    min_collision_distance: float = float("inf")
    max_equilibrium_residual: float = 0.0

    @property
    def iterations(self) -> int:
        return len(self.records) - 1


def object_pose_in_hand(p):
    """X_HO (RigidTransform) from the wrist part of p (X_OH)."""
    from pydrake.math import RigidTransform, RotationMatrix

    _, p_OH, rpy = split_parameters(np.asarray(p, dtype=float))
    return RigidTransform(RotationMatrix(rpy_matrix(*rpy)), p_OH).inverse()


@dataclass
class SgiIterate:
    """Everything an SGI run carries from one iteration to the next (what a Drake context
    holds for the SGI LeafSystem): the records so far, the current evaluation and state in
    use (f, λ, μ, z), the termination, and the step-length memory."""

    initial: Evaluation
    current: Evaluation
    state: tuple
    records: list
    termination: str | None
    detail: str
    alpha: float
    active_set: object
    t_start: float


class Sgi:
    """Runs SGI on a scenario; ``progress(i, record)`` is called after each iteration.

    ``run()`` does it all; ``start()`` then ``step()`` go one iteration at a time, and
    ``iterate()`` / ``restore()`` take the run's state out and put it back (the SGI
    LeafSystem keeps it in its context)."""

    def __init__(self, scenario, mode: str = "corrected", max_iterations: int | None = None,
                 progress=None):
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        if mode == "paper" and scenario.torque_limits:
            raise ValueError(PAPER_TORQUE_LIMITS)
        self.scenario = scenario
        self.mode = mode
        self.problem = scenario.problem()
        self.max_iterations = max_iterations or scenario.sgi.max_iterations
        self.progress = progress
        self.checker = self.problem.collision_checker(QUERY_DISTANCE)
        self.epsilon = scenario.epsilon
        self.delta = scenario.sgi.delta
        self.joint_margin = scenario.sgi.joint_margin
        self.collision_margin = scenario.sgi.collision_margin

    # --- checks -----------------------------------------------------------------------
    def clearance(self, p, q) -> float:
        """The clearance [m] at (p, q): SceneGraph's, from the pairs near enough to matter
        (``CollisionChecker.check_near``: the same value as a query of all pairs)."""
        return self.checker.check_near(q, object_pose_in_hand(p)).clearance

    def margin(self, q) -> float:
        return float(self.problem.kinematics.limit_margin(q).min())

    def _record(self, i, ev, state, step, dz_pred, dz_real, clearance, t0) -> IterationRecord:
        f, lam, mu, z = state
        F = float(np.linalg.norm(np.reshape(f, (-1, 3))[:, 2]))
        residual = float(np.linalg.norm(ev.G @ np.ravel(f) + self.problem.w_ext))
        return IterationRecord(i, ev.p.copy(), ev.q.copy(), np.reshape(f, (-1, 3)).copy(), np.array(lam),
                               np.array(mu), float(z), F, ev.inv_manipulability, ev.joint_limit_measure,
                               ev.z, step.copy(), dz_pred, dz_real, residual, self.margin(ev.q), clearance,
                               time.perf_counter() - t0, ev.p_OC.copy())

    # --- the loop, one iteration at a time (the SGI LeafSystem steps it) ----------------
    def start(self, p0=None) -> IterationRecord:
        """GFO at p0 (default: the scenario's initial grasp); iteration 0."""
        self._t_start = time.perf_counter()
        p0 = self.scenario.initial_parameters if p0 is None else np.asarray(p0, float)
        self.problem.reset_charts()  # p0 is in the scenario's initial charts
        ev = self.problem.evaluate(p0)
        self.initial = self.current = ev
        self._active_set = ev.gfo.active_set
        self._alpha = 1.0
        self._state = (ev.forces_local.reshape(-1), ev.lam, ev.mu, ev.z)
        clearance = self.clearance(ev.p, ev.q)
        self.records = [self._record(0, ev, self._state, np.zeros_like(p0), 0.0, 0.0,
                                     clearance, self._t_start)]
        self.termination, self.detail = None, ""
        first = self.records[0]
        if first.min_joint_margin < self.joint_margin:
            self.termination = "joint_limit"
            self.detail = (f"the initial grasp has a joint {first.min_joint_margin:.4g} rad from its "
                           f"limit, inside the scenario's joint_margin {self.joint_margin:g} rad")
        elif first.min_collision_distance < self.collision_margin:
            self.termination = "collision"
            self.detail = (f"the initial grasp's clearance {first.min_collision_distance * 1e3:.3g} mm "
                           f"is below the scenario's collision_margin {self.collision_margin * 1e3:g} mm")
        if self.progress:
            self.progress(0, first)
        return first

    def iterate(self) -> SgiIterate:
        return SgiIterate(self.initial, self.current, self._state, list(self.records), self.termination,
                          self.detail, self._alpha, self._active_set, self._t_start)

    def restore(self, it: SgiIterate) -> None:
        self.initial, self.current, self._state = it.initial, it.current, it.state
        self.problem.charts = it.current.charts
        self.records, self.termination, self.detail = list(it.records), it.termination, it.detail
        self._alpha, self._active_set, self._t_start = it.alpha, it.active_set, it.t_start

    @property
    def done(self) -> bool:
        return self.termination is not None

    def step(self) -> IterationRecord | None:
        """One SGI iteration; the new record, or None when the run has ended."""
        if self.done:
            return None
        i = len(self.records)
        if i > self.max_iterations:
            self.termination = "max_iterations"
            return None
        t0 = time.perf_counter()
        step_fn = self._paper_step if self.mode == "paper" else self._corrected_step
        ev = self.current
        outcome = step_fn(ev, self._state)
        if isinstance(outcome, tuple) and isinstance(outcome[0], str):
            self.termination, self.detail = outcome
            return None
        ev_new, state_new, step, dz_pred, clearance, stop = outcome
        if self.problem.local_charts:  # the next step moves in charts centred on the new contacts
            try:
                ev_new = self.problem.recenter(ev_new)  # (keeps the charts it had when it raises)
            except (ChartError, GfoInfeasibleError, IkError) as err:
                # The charts at the new contacts model the surface otherwise than the step's did
                # (a coarse mesh: a patch there, a facet's plane here): the step is not taken.
                self.termination = "surface_edge"
                self.detail = (f"re-centred on the step's contacts, the surface's charts give another "
                               f"grasp there ({type(err).__name__}: {err}); the run ends at the last grasp")
                return None
            if self.mode == "corrected":
                state_new = (ev_new.forces_local.reshape(-1), ev_new.lam, ev_new.mu, ev_new.z)
        record = self._record(i, ev_new, state_new, step, dz_pred, ev_new.z - ev.z, clearance, t0)
        self.records.append(record)
        self.current, self._state = ev_new, state_new
        if self.progress:
            self.progress(i, record)
        if stop:
            self.termination, self.detail = stop
        elif i == self.max_iterations:
            self.termination = "max_iterations"
        return record

    def result(self) -> SgiResult:
        records = self.records
        ev = self.current
        final = self.problem.evaluate(ev.p, ev.q) if self.mode == "paper" else ev
        return SgiResult(
            scenario=self.scenario.name, mode=self.mode, termination=self.termination or "max_iterations",
            records=records, initial=self.initial, final=final,
            wall_time_s=time.perf_counter() - self._t_start, detail=self.detail,
            min_joint_margin=min(r.min_joint_margin for r in records),
            min_collision_distance=min(r.min_collision_distance for r in records),
            max_equilibrium_residual=max(r.equilibrium_residual for r in records),
        )

    def run(self, p0=None) -> SgiResult:
        """The whole run: start, then step until it ends."""
        self.start(p0)
        while self.step() is not None:
            pass
        return self.result()

    def _direction(self, dz_dp: np.ndarray) -> np.ndarray:
        """Alg. 2: dp_i = −ε_i if ∂z/∂p_i > 0 else +ε_i (a zero derivative does not move)."""
        return -self.epsilon * np.sign(dz_dp)

    def paper_epsilon(self, ev: Evaluation, s) -> np.ndarray:
        """Paper mode's ε (one per parameter) at ``ev``: "an appropriate and sufficiently small parameter
        perturbation" (the paper, after its ref. [25]), made concrete as equal distances.
        A contact coordinate moves its contact point by PAPER_STEP_M (ε_u = step/‖∂p_OC/∂u‖,
        the surface's own metric), the wrist translates by PAPER_STEP_M and turns by
        PAPER_STEP_M over its reach (the farthest contact from the wrist), so every part of the
        hand moves about the same small distance. Then the whole step is shrunk, if need be,
        so that the predicted joint motion ``|(dq/dp)·dp|`` stays within PAPER_JOINT_FRACTION of
        each joint's range."""
        _, p_OH, _ = split_parameters(ev.p)
        frames = s.frames
        metres = np.empty(ev.p.size)
        metres[:-6] = np.linalg.norm(frames.dp, axis=-1).reshape(-1)  # ‖∂p_OC/∂(u, v)‖
        reach = float(np.linalg.norm(frames.p_OC - p_OH, axis=1).max())
        metres[-6:-3] = 1.0
        metres[-3:] = reach
        epsilon = PAPER_STEP_M / np.maximum(metres, 1e-9)
        kin = self.problem.kinematics
        dq = np.abs(s.dq_dp @ (epsilon * np.sign(s.dz_dp)))
        allowed = PAPER_JOINT_FRACTION * (kin.upper - kin.lower)
        worst = float(np.max(dq / allowed))
        return epsilon / worst if worst > 1.0 else epsilon

    def _paper_step(self, ev: Evaluation, state):
        f, lam, mu, z = state
        # Linearised at the propagated state, the initial GFO's active set held: the
        # state is never re-solved.
        s = sensitivity_at(self.problem, ev, (f, lam, mu), self._active_set)
        epsilon = self.paper_epsilon(ev, s)
        dp = -epsilon * np.sign(s.dz_dp)
        # A joint that the step would take past its limit: hold the parameters that push
        # it there and move the others (the paper's run "terminates without violating
        # joint limits"; Alg. 1 would stop at the first touch).
        for _ in range(MAX_MASKINGS):
            pushes = self._toward_joint_limits(s, dp, ev.q + s.dq_dp @ dp, margin=0.0)
            if not pushes.any():
                break
            dp = np.where(pushes, 0.0, dp)
        dz = float(s.dz_dp @ dp)
        if -dz < self.delta:
            return "converged", (f"predicted decrease {-dz:.3g} below δ with the parameters that "
                                 "push a joint past its limit held")
        p_new = ev.p + dp
        try:
            q_new, _ = self.problem.solve_ik(p_new, ev.q)
        except IkError as err:
            return "ik_failure", str(err)
        except ChartError as err:
            return "surface_edge", str(err)
        if self.margin(q_new) < 0.0:  # Alg. 1: while q ∈ Q (the limits themselves)
            return "joint_limit", "the next step would take a joint beyond its limit"
        clearance = self.clearance(p_new, q_new)
        if clearance < self.collision_margin:
            return "collision", f"clearance {clearance * 1000:.3f} mm below the margin"
        try:
            ev_new = self.problem.evaluate(p_new, q_new, warm=ev.gfo)  # true state, for the trace only
        except GfoInfeasibleError as err:
            return "solver_failure", str(err)
        state_new = (f + s.df_dp @ dp, lam + s.dlam_dp @ dp, mu + s.dmu_dp @ dp, z + dz)
        stop = None
        window = [r.z_true for r in self.records[-PAPER_STALL_ITERATIONS:]] + [ev_new.z]
        if len(self.records) >= PAPER_STALL_ITERATIONS and window[0] - min(window[1:]) < self.delta:
            stop = ("converged", f"the true z fell by less than δ = {self.delta:g} over the last "
                    f"{PAPER_STALL_ITERATIONS} steps (progress stalled)")
        return ev_new, state_new, dp, dz, clearance, stop

    def _corrected_step(self, ev: Evaluation, state):
        s = sensitivity_at(self.problem, ev)
        direction = self._direction(s.dz_dp)
        # Hold at once what the first-order prediction of the first try already shows
        # pushing a joint into its margin (it would only cost failed trials).
        q_predicted = ev.q + s.dq_dp @ (self._alpha * direction)
        pushes = self._toward_joint_limits(s, direction, q_predicted)
        direction = np.where(pushes, 0.0, direction)
        for held in range(MAX_MASKINGS):
            predicted = float(s.dz_dp @ direction)
            if -predicted < self.delta:
                return "converged", (f"predicted decrease {-predicted:.3g} below δ" if held == 0 else
                                     "no descent direction keeps the joint-limit and collision margins")
            outcome, blocking_q = self._line_search(ev, direction, predicted, s)
            if not isinstance(outcome[0], str) or outcome[0] not in ("joint_limit", "collision"):
                return outcome
            if outcome[0] == "joint_limit":
                pushes = self._toward_joint_limits(s, direction, blocking_q)
                if not pushes.any():
                    return outcome
                # Hold the parameters that push into the limit; move the others.
                direction = np.where(pushes, 0.0, direction)
            else:
                # Slide along the collision margin: drop the direction's component that
                # lowers the clearance, and lean slightly away from the obstacle.
                g = self._clearance_gradient(ev)
                gg = g @ (g * self.epsilon**2)
                if gg <= 0:
                    return outcome
                along = min(0.0, g @ direction) / gg
                direction = direction - (along - 0.1 / np.sqrt(gg)) * g * self.epsilon**2
        return outcome

    def _toward_joint_limits(self, s, direction, q_blocked, margin: float | None = None) -> np.ndarray:
        """Parameters whose step drives a joint at its margin (default the scenario's
        joint_margin) further toward its limit."""
        kin = self.problem.kinematics
        margin = self.joint_margin if margin is None else margin
        near = np.flatnonzero(kin.limit_margin(q_blocked) < margin)
        toward = np.sign(q_blocked - (kin.upper + kin.lower) / 2)
        return (s.dq_dp[near] * direction * toward[near, None] > 0).any(axis=0)

    def _clearance_gradient(self, ev: Evaluation) -> np.ndarray:
        """∂(clearance)/∂p by forward differences of re-solved IK (only when blocked)."""
        base = self.clearance(ev.p, ev.q)
        gradient = np.zeros(ev.p.size)
        for i in range(ev.p.size):
            h = 0.05 * self.epsilon[i] or 1e-6
            p_i = ev.p.copy()
            p_i[i] += h
            try:
                q_i, _ = self.problem.solve_ik(p_i, ev.q)
            except IkError:
                continue
            gradient[i] = (self.clearance(p_i, q_i) - base) / h
        return gradient

    def _line_search(self, ev: Evaluation, direction, predicted, s):
        """Halve the step until it keeps the margins and lowers z (Armijo). The first try
        is the last accepted step (doubled after a first-try success, at most ε); IK and
        the GFO start from the first-order prediction q + (dq/dp)·dp, x + (dx/dp)·dp."""
        reasons = []
        alpha = self._alpha
        q_trial = ev.q
        first = True
        for _ in range(MAX_HALVINGS + 1):
            if alpha < 0.5**MAX_HALVINGS:
                break
            dp = alpha * direction
            p_new = ev.p + dp
            warm = replace(ev.gfo, forces_local=ev.gfo.forces_local + (s.df_dp @ dp).reshape(-1, 3),
                           lam=ev.gfo.lam + s.dlam_dp @ dp, mu=ev.gfo.mu + s.dmu_dp @ dp)
            try:
                ev_new = self.problem.evaluate(p_new, ev.q + s.dq_dp @ dp, warm=warm)
            except IkError as err:
                reasons.append(("ik_failure", str(err)))
            except ChartError as err:
                reasons.append(("surface_edge", str(err)))
            except GfoInfeasibleError as err:
                reasons.append(("solver_failure", str(err)))
            else:
                q_trial = ev_new.q
                clearance = self.clearance(ev_new.p, ev_new.q)
                if self.margin(ev_new.q) < self.joint_margin:
                    reasons.append(("joint_limit", "every shortened step leaves the joint-limit margin"))
                elif clearance < self.collision_margin:
                    reasons.append(("collision", "every shortened step breaks the collision margin"))
                elif ev_new.z <= ev.z + ARMIJO * alpha * predicted:
                    self._alpha = min(1.0, 2 * alpha) if first else alpha
                    state_new = (ev_new.forces_local.reshape(-1), ev_new.lam, ev_new.mu, ev_new.z)
                    # Alg. 1's test on the step taken: a predicted decrease below δ ends it.
                    stop = None if -alpha * predicted >= self.delta else (
                        "converged", f"predicted decrease {-alpha * predicted:.3g} below δ")
                    return (ev_new, state_new, dp, alpha * predicted, clearance, stop), q_trial
                else:
                    reasons.append(("converged", "no shortened step lowers z"))
            alpha /= 2
            first = False
        # The shortest step's obstacle names the end: a limit or collision that no
        # shortening avoids, or (converged) no step that lowers z.
        return reasons[-1], q_trial


def run_sgi(scenario, mode: str = "corrected", max_iterations: int | None = None, progress=None) -> SgiResult:
    """Run SGI on ``scenario`` from its initial grasp."""
    return Sgi(scenario, mode, max_iterations, progress).run()
