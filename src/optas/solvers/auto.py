"""``CasADiSolver.setup("auto")``: the fastest reliable configuration for a built problem.

The choice is a table (:data:`RULES`), read top to bottom: the first rule whose
test accepts the problem decides the plugin, its options, and whether the
control-loop fast path and compiled code are used. Every rule was measured on
the project's benchmarks (``benchmarks/README.md``); the reason it gives says
what it is for. User options passed with ``"auto"`` go over the rule's.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable, Dict, Tuple

from ..codegen import find_compiler
from .casadi_options import merge_under, plugin_available

if TYPE_CHECKING:
    from ..optimization import Optimization


@dataclass(frozen=True)
class Choice:
    """What ``setup("auto")`` picked, and why.

    Attributes:
        plugin: the CasADi plugin.
        options: its options (before optas's quiet and tight defaults).
        fast: the control-loop fast path is on.
        compile: generated C code is compiled (only where a C compiler exists).
        reason: the rule that decided, in words.
        rescue: the plugin a rule names to solve again what ``plugin`` fails ("": the rule names none,
            and :attr:`fallback` is the default chain of :func:`fallback_chain`).
        elastic: the penalty weight of elastic equalities (:mod:`optas.solvers.elastic`; 0: none).
        fallback: the plugins that solve again, in turn, what the one before them fails, within the
            same ``solve()`` (:func:`choose` fills it; ``setup("auto", rescue=False)``: none).
    """

    plugin: str
    options: Dict = field(default_factory=dict)
    fast: bool = True
    compile: bool = False
    reason: str = ""
    rescue: str = ""
    elastic: float = 0.0
    fallback: Tuple[str, ...] = ()

    def __str__(self) -> str:
        how = (", elastic equalities" if self.elastic else "") + (
            ", fast path" + (", compiled" if self.compile else "") if self.fast else "")
        chain = self.fallback or ((self.rescue,) if self.rescue else ())
        then = f"; then {', then '.join(chain)} if {self.plugin} fails" if chain else ""
        return f"{self.plugin}{how}: {self.reason}{then}"


@dataclass(frozen=True)
class Shape:
    """What the choice looks at: the problem's kind and size.

    Attributes:
        kind: ``"minlp"``, ``"qp"`` (quadratic cost, linear constraints) or ``"nlp"``.
        nx: decision variables; ng: constraint rows.
        stages: the most time steps of any model state (1 for a single-step problem).
        quadratic_cost: the cost is quadratic in the decision variables (its Hessian is constant).
        step_order: steps of the problem's optimal-control layout (:meth:`Optimization.stage_layout`),
            looked for only in an NLP of at least :data:`~optas.stage_functions.MIN_STEPS` steps, or of
            two with real-time iterations; 0 when there is none (or it was not looked for).
        real_time: the solver takes real-time iterations (``setup(..., real_time_iterations=k)``).
        collision: the problem has rows added without curvature (the signed distances of
            ``add_collision_avoidance``).
        nonlinear_equalities: it has nonlinear equality rows (an IK target).
    """

    kind: str
    nx: int
    ng: int
    stages: int
    quadratic_cost: bool = False
    step_order: int = 0
    real_time: bool = False
    collision: bool = False
    nonlinear_equalities: bool = False


def shape_of(opt: Optimization, real_time: bool = False) -> Shape:
    """The :class:`Shape` of a built problem (``real_time``: solved by real-time iterations)."""
    if opt.has_discrete_variables:
        kind = "minlp"
    elif opt.is_cost_quadratic() and opt.is_constraints_linear():
        kind = "qp"
    else:
        kind = "nlp"
    stages = max([slot.shape[1] for slot in opt.layout.x_aliases.values()] or [1])
    return Shape(kind, opt.nx, opt.ng, stages, bool(opt.is_cost_quadratic()),
                 _step_order(opt, kind, stages, real_time), bool(real_time), bool(opt.curvature_free_rows.any()),
                 any(c.is_equality and not c.is_linear and c.bound_indexes is None for c in opt.constraints))


def _step_order(opt: Optimization, kind: str, stages: int, real_time: bool = False) -> int:
    """Steps of ``opt``'s layout in step order (0: none), for a long NLP or a controller's trajectory
    only: finding it costs 0.04 s at T = 200, which the solver that uses it (fatrop, HPIPM) would
    spend anyway."""
    from ..stage_functions import MIN_STEPS
    from ..stages import NotStaged

    if kind != "nlp" or stages < (2 if real_time else MIN_STEPS):
        return 0
    try:
        return len(opt.stage_layout().nx)
    except NotStaged:
        return 0


#: SQP over a dense active-set QP with eigen-reflect convexification: the fig-8 IK step (7 variables,
#: with the manipulability term) in 55 µs, every cycle solved; the pose IK from the middle of the joint
#: ranges in 0.13 ms, 200 of 200 targets solved. Regularising the Hessian instead solved the fig-8 steps
#: in 52 µs but none of those targets (the iteration limit each time); and DAQP needs a primal tolerance
#: of 1e-9 there (at its default 1e-6 sqpmethod stopped at a tiny step on 10 of the 200).
SQP_SMALL = {"qpsol": "daqp", "convexify_strategy": "eigen-reflect", "tol_du": 1e-5, "max_iter": 100,
             "qpsol_options": {"daqp": {"primal_tol": 1e-9}}}
#: SQP over qrqp with eigen-reflect convexification: pose IK, trajectories of the arm and other
#: problems of up to a few hundred variables whose cost is not quadratic (forward kinematics);
#: eigen-reflect keeps qrqp's steps well posed where the exact Hessian is indefinite.
SQP_MEDIUM = {"qpsol": "qrqp", "convexify_strategy": "eigen-reflect", "max_iter": 100}
#: SQP over qrqp on the exact Hessian: trajectories with a quadratic cost and nonlinear constraints
#: (the point-mass MPC with a moving obstacle: every cycle solved; with eigen-reflect 298 of 300).
SQP_QUADRATIC_COST = {"qpsol": "qrqp", "max_iter": 100}
#: real-time iterations over HPIPM (acados' Riccati-recursion interior point) in step order: the arm MPC
#: of the benchmarks (KUKA LWR, T = 20, 280 variables, a sphere obstacle at every step), 300 cycles, two
#: rounds interleaved with qrqp: median 0.71–0.76 ms and p99 1.10–1.21 ms per cycle, every cycle solved,
#: against 0.74–0.77 and 3.4–3.5 ms over qrqp (SQP_MEDIUM), whose active set grows by one obstacle row per
#: iteration (~0.13 ms each) when the target passes behind the obstacle; the same tracking. Its
#: "speed_abs" mode with residuals to 1e-9 and a first barrier parameter of 0.1: repeated real-time steps at
#: fixed parameters then end within 4e-6 of IPOPT's optimum on the point-mass plans of the tests (1e-4 at
#: the mode's own tolerances; residuals to 1e-10 took 5.7 ms a cycle). A barrier parameter stopped at 1e-6
#: or 1e-7 instead took 10–20 % off the arm's cycle, but those plans then ended 1e-3 to 6e-3 from the
#: optimum (an interior point keeps μ/λ off its active bounds); starting it at 0.1 rather than 1 took 8 %
#: off (14 blocks of 50 cycles, interleaved), at the same accuracy; at 0.01 7 % of the arm's cycles
#: failed. To convergence HPIPM's answers never met sqpmethod's tolerance, so this rule is for
#: real-time iterations only.
SQP_RTI_STEPS = {"qpsol": "hpipm", "convexify_strategy": "eigen-reflect",
                 "qpsol_options": {"hpipm": {"mode": "speed_abs", "mu0": 0.1, "res_g_max": 1e-9, "res_b_max": 1e-9,
                                             "res_d_max": 1e-9, "res_m_max": 1e-9}}}
#: fatrop on a long plan in step order, to a tolerance of 1e-6 (IPOPT's acceptable level). At its
#: default 1e-8 it stopped at a tiny step, reported as a failure, on 8 of 18 variants of the benchmarks'
#: long-horizon plan (T = 50, 100, 200) whose active obstacle makes its Riccati recursion regularise
#: (dual infeasibility 1e-7 by then); at 1e-7 it failed 7 of 30 random variants at T = 200. At 1e-6 it
#: solved all 18 and 29 of the 30 (IPOPT failed the 30th too), its cost within 0.1 % of IPOPT's (3.8 %
#: on one plan whose cost is near zero, 3e-4), in 0.75–0.8× IPOPT's time interpreted and about a quarter
#: of it compiled. The barrier parameter falls as μ^1.8 once a barrier problem is solved (fatrop's and
#: IPOPT's default μ^1.5): on 49 variants of that plan (T = 50 to 800, obstacle, radius and lap size
#: drawn at random) fatrop solved all 49 either way, in 1066 iterations instead of 1166 and 6.2 s instead
#: of 8.0 s, its cost within 0.45 % of IPOPT's on every plan (at μ^1.5: 18 % on one, 1.4 % on another);
#: μ^2 failed one of them.
FATROP_LONG = {"fatrop": {"tolerance": 1e-6, "mu_superlinear_decrease_power": 1.8}}
#: steps up to which a plan goes to fatrop: CasADi's fatrop interface takes time quadratic in the
#: steps to set up from a compiled library (0.17, 0.80 and 2.4 s at T = 200, 400 and 800). Setup and
#: solve together, at T = 800 fatrop was the faster (4.8 s against IPOPT's 6.7 s), at T = 1600 IPOPT
#: (10.6 s against 15.7 s, fatrop's setup alone 14 s). The quadratic setup is paid once per problem
#: (codegen.nlpsol_from_library saves the set-up plugin), but a first use above 1000 steps would be long
FATROP_MAX_STEPS = 1000

#: elastic equalities' penalty weight for a collision IK (optas.solvers.elastic): on the LWR scene of the
#: benchmarks (targets up to 1.7 m from the home seed) SQP over DAQP solved 25 of 50 targets from home
#: without it, 44 with it (IPOPT, the rescue, the other 6), at a median of 2.2 ms a solve compiled
COLLISION_ELASTIC = 10.0
#: IPOPT on a plan with collision rows: the adaptive barrier update and IPOPT's acceptable tolerance
#: (the answer's rows are checked to 1e-6 anyway): 0.81 s against 1.10 s a plan at T = 40 on the LWR scene,
#: every plan solved; SQP over PIQP solved 4 of 5 (0.67 s), fatrop 2 and SQP over HPIPM 1
IPOPT_COLLISION_PLAN = {"ipopt.mu_strategy": "adaptive", "ipopt.tol": 1e-6}

#: (test, choice) rows, first match wins
RULES: Tuple[Tuple[Callable[[Shape], bool], Choice], ...] = (
    (lambda s: s.kind == "minlp",
     Choice("bonmin", {}, False, False, "integer variables: bonmin (branch and bound over IPOPT)")),
    (lambda s: s.kind == "qp" and s.nx <= 400,
     Choice("daqp", {}, True, True, "a QP of at most 400 variables: DAQP's dense active set")),
    (lambda s: s.kind == "qp",
     Choice("highs", {}, True, False, "a large sparse QP: HiGHS")),
    (lambda s: s.real_time and s.step_order > 1 and s.nx <= 600,
     Choice("sqpmethod", SQP_RTI_STEPS, True, True, "real-time iterations on a trajectory of at most 600 "
                                                   "variables in step order: SQP over HPIPM (a Riccati "
                                                   "recursion over the steps)")),
    (lambda s: s.collision and s.stages == 1 and s.nx <= 50 and s.nonlinear_equalities,
     Choice("sqpmethod", SQP_SMALL, True, True, "an NLP of at most 50 variables with collision rows and nonlinear "
                                                "equalities (a collision-free IK): SQP over DAQP with elastic "
                                                "equalities, every step a feasible QP however far the seed",
            rescue="ipopt", elastic=COLLISION_ELASTIC)),
    (lambda s: s.collision and s.stages == 1 and s.nx <= 50,
     Choice("sqpmethod", SQP_SMALL, True, True, "an NLP of at most 50 variables with collision rows: SQP over DAQP",
            rescue="ipopt")),
    (lambda s: s.collision,
     Choice("ipopt", IPOPT_COLLISION_PLAN, True, False, "a plan with collision rows: IPOPT (adaptive barrier), "
                                                        "interpreted (its functions compile for minutes)")),
    (lambda s: s.stages == 1 and s.nx <= 50,
     Choice("sqpmethod", SQP_SMALL, True, True, "an NLP of at most 50 variables: SQP over DAQP (eigen-reflect "
                                                "convexification)")),
    (lambda s: s.stages > 1 and s.nx <= 600 and s.quadratic_cost,
     Choice("sqpmethod", SQP_QUADRATIC_COST, True, True, "a trajectory of at most 600 variables with a quadratic "
                                                         "cost: SQP over qrqp (exact Hessian)")),
    (lambda s: s.nx <= 600,
     Choice("sqpmethod", SQP_MEDIUM, True, True, "an NLP of at most 600 variables: SQP over qrqp (eigen-reflect "
                                                 "convexification)")),
    # benchmarks/cases/long_horizon.py (T = 200, 2793 variables): a Riccati recursion over the steps
    # instead of a sparse factorisation; the first setup compiles (3–9 s wall), later ones load the
    # library from the cache. IPOPT takes over what fatrop fails: fatrop is the faster, IPOPT the more
    # reliable of the two
    (lambda s: 0 < s.step_order <= FATROP_MAX_STEPS,
     Choice("fatrop", FATROP_LONG, True, True, "a plan of 50 to 1000 steps in step order: fatrop (a Riccati "
                                               "recursion over the steps), compiled (its repeated steps as "
                                               "mapped step functions)", rescue="ipopt")),
    # a long NLP without a step order: IPOPT's sparse factorisation
    (lambda s: True,
     Choice("ipopt", {}, True, False, "a large NLP: IPOPT (sparse interior point, MUMPS)")),
)


def options_under(choice: Choice, user: Dict) -> Dict:
    """The options ``setup("auto", user)`` creates ``choice``'s plugin with: the user's over the
    rule's, one level down; a QP plugin of the user's own gets none of the rule's settings for its
    QP plugin (DAQP's tolerances, HPIPM's mode)."""
    rule = {k: (dict(v) if isinstance(v, dict) else v) for k, v in choice.options.items()}
    theirs = user.get("qpsol")
    if theirs is not None and theirs != rule.get("qpsol"):
        rule.get("qpsol_options", {}).pop(rule.get("qpsol"), None)
    return merge_under(rule, dict(user))


def _qp_available(name: str) -> bool:
    return plugin_available("qp", name)


#: the QP plugin that first solves again what a QP pick (DAQP, HiGHS) fails: OSQP (ADMM, to optas's
#: eps 1e-8), which solved every variant below. On the joint-plan QP of issue 30 (T = 40, 7 joints, 553
#: variables, random starts and goals) DAQP failed 40 of 40 ("not converged (backend: 0)", 2–3 ms, its
#: point the seed); OSQP, qrqp, PIQP and IPOPT then solved all 40, within 8e-9 of IPOPT's optimum at
#: 1e-12, in a median of 0.83, 0.21, 0.53 and 3.3 ms (HiGHS: 31 ms). With the goal rows stated twice and
#: with a cost 1e-6 times smaller the same; with a linear cost (an LP, degenerate) OSQP took 0.61 ms, PIQP
#: 0.54, qrqp 0.5–0.8 s a solve, and proxqp failed 3 of 6. PIQP, as robust, prints a warning to stderr from
#: the solve on any row without bounds (optas frees rows implied by others, such as a goal stated twice).
QP_FALLBACK = "osqp"
#: the last plugin of every chain: the most robust NLP plugin here (a QP is an NLP to it)
LAST_FALLBACK = "ipopt"


def fallback_chain(kind: str, plugin: str, rescue: str = "") -> Tuple[str, ...]:
    """The plugins that solve again, in turn, what ``plugin`` fails on a problem of ``kind`` (a
    :class:`Shape` kind): the rule's own ``rescue`` if it names one, for a QP then :data:`QP_FALLBACK`
    (if installed and not the pick), and :data:`LAST_FALLBACK` last; never the pick itself, and none
    for integer variables (IPOPT would drop them)."""
    if kind == "minlp":
        return ()
    chain = [rescue] if rescue else []
    if kind == "qp" and _qp_available(QP_FALLBACK):
        chain.append(QP_FALLBACK)
    chain.append(LAST_FALLBACK)
    return tuple(dict.fromkeys(name for name in chain if name != plugin))


def choose(opt: Optimization, real_time_iterations: int = 0) -> Choice:
    """The configuration for ``opt`` (see :data:`RULES`), solved by ``real_time_iterations`` SQP steps
    per solve (0: to convergence); ``compile`` only where a C compiler exists, and a rule whose inner
    QP plugin is not installed is passed over. Its :attr:`~Choice.fallback` is :func:`fallback_chain`'s."""
    shape = shape_of(opt, real_time=bool(real_time_iterations))
    for test, choice in RULES:
        qpsol = choice.options.get("qpsol")
        if test(shape) and (qpsol is None or _qp_available(qpsol)):
            compiled = choice.compile and find_compiler() is not None
            reason = choice.reason + ("" if compiled or not choice.compile else " (no C compiler: interpreted)")
            return Choice(choice.plugin, dict(choice.options), choice.fast, compiled, reason, choice.rescue,
                          choice.elastic, fallback_chain(shape.kind, choice.plugin, choice.rescue))
    raise AssertionError("the last rule accepts every problem")
