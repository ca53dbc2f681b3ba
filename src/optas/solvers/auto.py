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
    """

    plugin: str
    options: Dict = field(default_factory=dict)
    fast: bool = True
    compile: bool = False
    reason: str = ""

    def __str__(self) -> str:
        how = ", fast path" + (", compiled" if self.compile else "") if self.fast else ""
        return f"{self.plugin}{how}: {self.reason}"


@dataclass(frozen=True)
class Shape:
    """What the choice looks at: the problem's kind and size.

    Attributes:
        kind: ``"minlp"``, ``"qp"`` (quadratic cost, linear constraints) or ``"nlp"``.
        nx: decision variables; ng: constraint rows.
        stages: the most time steps of any model state (1 for a single-step problem).
        quadratic_cost: the cost is quadratic in the decision variables (its Hessian is constant).
    """

    kind: str
    nx: int
    ng: int
    stages: int
    quadratic_cost: bool = False


def shape_of(opt: Optimization) -> Shape:
    """The :class:`Shape` of a built problem."""
    if opt.has_discrete_variables:
        kind = "minlp"
    elif opt.is_cost_quadratic() and opt.is_constraints_linear():
        kind = "qp"
    else:
        kind = "nlp"
    stages = max([slot.shape[1] for slot in opt.layout.x_aliases.values()] or [1])
    return Shape(kind, opt.nx, opt.ng, stages, bool(opt.is_cost_quadratic()))


#: SQP over a dense active-set QP, convexified by regularisation: the fig-8 IK step
#: (7 variables, with the manipulability term) in 0.05 ms, every cycle solved.
SQP_SMALL = {"qpsol": "daqp", "convexify_strategy": "regularize", "tol_du": 1e-5, "max_iter": 100}
#: SQP over qrqp with eigen-reflect convexification: pose IK, trajectories of the arm and other
#: problems of up to a few hundred variables whose cost is not quadratic (forward kinematics);
#: eigen-reflect keeps qrqp's steps well posed where the exact Hessian is indefinite.
SQP_MEDIUM = {"qpsol": "qrqp", "convexify_strategy": "eigen-reflect", "max_iter": 100}
#: SQP over qrqp on the exact Hessian: trajectories with a quadratic cost and nonlinear constraints
#: (the point-mass MPC with a moving obstacle: every cycle solved; with eigen-reflect 298 of 300).
SQP_QUADRATIC_COST = {"qpsol": "qrqp", "max_iter": 100}

#: (test, choice) rows, first match wins
RULES: Tuple[Tuple[Callable[[Shape], bool], Choice], ...] = (
    (lambda s: s.kind == "minlp",
     Choice("bonmin", {}, False, False, "integer variables: bonmin (branch and bound over IPOPT)")),
    (lambda s: s.kind == "qp" and s.nx <= 400,
     Choice("daqp", {}, True, True, "a QP of at most 400 variables: DAQP's dense active set")),
    (lambda s: s.kind == "qp",
     Choice("highs", {}, True, False, "a large sparse QP: HiGHS")),
    (lambda s: s.stages == 1 and s.nx <= 50,
     Choice("sqpmethod", SQP_SMALL, True, True, "an NLP of at most 50 variables: SQP over DAQP (regularised "
                                                "Hessian)")),
    (lambda s: s.stages > 1 and s.nx <= 600 and s.quadratic_cost,
     Choice("sqpmethod", SQP_QUADRATIC_COST, True, True, "a trajectory of at most 600 variables with a quadratic "
                                                         "cost: SQP over qrqp (exact Hessian)")),
    (lambda s: s.nx <= 600,
     Choice("sqpmethod", SQP_MEDIUM, True, True, "an NLP of at most 600 variables: SQP over qrqp (eigen-reflect "
                                                 "convexification)")),
    # benchmarks/cases/long_horizon.py (T = 200, 2793 variables): IPOPT's sparse factorisation
    (lambda s: True,
     Choice("ipopt", {}, True, False, "a large NLP: IPOPT (sparse interior point, MUMPS)")),
)


def choose(opt: Optimization) -> Choice:
    """The configuration for ``opt`` (see :data:`RULES`); ``compile`` only where a C compiler exists."""
    shape = shape_of(opt)
    for test, choice in RULES:
        if test(shape):
            compiled = choice.compile and find_compiler() is not None
            reason = choice.reason + ("" if compiled or not choice.compile else " (no C compiler: interpreted)")
            return Choice(choice.plugin, dict(choice.options), choice.fast, compiled, reason)
    raise AssertionError("the last rule accepts every problem")
