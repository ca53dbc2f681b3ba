"""A small NLP's whole solve as one generated C function, which checks its own answer.

CasADi generates C for sqpmethod's whole loop (over qrqp or DAQP), problem
functions and plugin together. On the KUKA LWR pose IK, from the middle of the joint
ranges, that loop solves in 0.61 ms against 1.19 ms for the interpreted loop
over compiled problem functions (one process, interleaved), with the
interpreted plugin's iterates (bit-identical without ``-march=native``, up to
rounding with it). Two things about that code decide how it is used:

* It returns 0 whatever happened: a loop that stopped at ``max_iter`` looks
  like a solution. So the function also returns the KKT measures of its
  answer (:func:`kkt_checks`), and :class:`KKTTest` confirms an answer only
  when they pass: sqpmethod's own ``‖∇L‖∞ < tol_du``, unscaled as sqpmethod
  tests it, and every multiplier consistent with its bound. The caller solves
  any other entry again through the interpreted plugin, which then reports
  its own status.
* It keeps sqpmethod's working data (pointers into the caller's work arrays,
  set at every call) in a static array, one slot per memory, and CasADi's
  thread map runs every thread on the same slot: two threads overwrite each
  other's pointers and crash (here, 7 of 8 runs of a 2-thread map of 2000
  entries). DAQP's generated interface does the same with its own data.
  :func:`reentrant` moves those structs onto the stack, which makes the
  function reentrant: its thread map then gives answers bit-identical to its
  serial map (60 of 60 runs). CasADi's generated HPIPM call keeps its block
  tables in statics of the function, filled at every call: they move onto the
  stack too. Where the generated source is not as expected, the library is
  compiled without that patch, every call holds its lock (:func:`lock_for`)
  and threads are refused. HPIPM's options are completed in either case
  (:func:`complete_hpipm_options`); where they cannot be, no loop is
  generated.
* Real-time iterations (``setup(..., real_time_iterations=k)``) end before
  the KKT measures pass: a loop that returned 0 took its steps without a
  failed QP (a QP that fails makes it return -1000), so its answer stands as a
  real-time iteration, judged by the constraints like any other
  (:attr:`KKTTest.real_time`).

Only small problems get a generated loop: above :data:`MAX_INSTRUCTIONS`
problem-function instructions, gcc's time grows while the loop's own overhead,
which the generated code removes, becomes a small share of a solve. That
overhead is per call, not per instruction: the interpreted plugin reads the
process CPU clock (a system call, 0.7 µs here) before and after every function
and QP it calls, 16 times in a one-iteration solve. So problems of a few
variables, solved in one or two iterations in a control loop, get a larger
budget (:func:`instruction_budget`).
"""

from __future__ import annotations

import math
import re
import threading
import warnings
from typing import TYPE_CHECKING, Any, Callable, Dict, NamedTuple, Optional, Union

import casadi as cs
import numpy as np

from ..codegen import LARGE_CODE, compile_function, function_hash, nlp_flags, options_key, plugin_build_needs
from ..optimization import Optimization, finite_or_inf, violation_measure

if TYPE_CHECKING:
    from .staged import StepOrder

#: problem-function instructions (the plugin's own f, g and derivative functions) up to which the whole
#: loop is generated
MAX_INSTRUCTIONS = LARGE_CODE
#: variables up to which a problem gets :data:`MAX_INSTRUCTIONS_SMALL` instead
SMALL_NX = 50
#: the budget of a problem of at most SMALL_NX variables: the fig-8 step with the manipulability term (7
#: variables, about 35,000 instructions, most of them its Hessian, one iteration per cycle) solves in
#: 60 µs with its loop generated against 75 µs interpreted (1500 cycles, the same answers), after a
#: first compile of 7.6 s
MAX_INSTRUCTIONS_SMALL = 3 * LARGE_CODE
#: NLP plugins whose whole loop CasADi generates here, and whose generated iterates equal the interpreted ones
GENERATED_LOOP_NLP = ("sqpmethod",)


#: QP plugins of sqpmethod whose generated code compiles here (DAQP's and HPIPM's with the headers and
#: libraries of CasADi's wheel: codegen.plugin_build_needs)
GENERATED_QP = ("qrqp", "daqp", "hpipm")
#: the plugin functions counted against the instruction budget
_PLUGIN_FUNCTIONS = ("nlp_f", "nlp_g", "nlp_grad_f", "nlp_jac_g", "nlp_jac_fg", "nlp_hess_l")
#: the stationarity bound for plugins that do not test ‖∇L‖ themselves: scaled by max(1, ‖∇f‖∞)
STATIONARITY_TOL = 1e-6

#: the generated line that points a plugin's data at its static slot: (data type, function)
_STATIC_DATA = re.compile(r"struct (casadi_\w+_data)\* d=&(\w+)_mem\[mem\];")
#: data types that may move onto the stack: sqpmethod's, whose every field its call sets, and DAQP's,
#: when its generated init and free do nothing (:func:`_stack_safe`)
_STACK_DATA = ("casadi_sqpmethod_data", "casadi_daqp_data")
#: a generated HPIPM call's block tables: function statics, every entry set at each call
_HPIPM_BLOCKS = re.compile(r"^(\s+)static (struct casadi_hpipm_block )", re.M)
#: names the patch in the cache key (a new patch must get a new name)
PATCH_ID = "optas-sqpmethod-patches-3"
#: memories the generated library may hand out (its default is one: a second solver of the same problem
#: in one process would fail to get one)
MAX_MEMORIES = 256


class GeneratedLoop(NamedTuple):
    """A generated whole solve (:func:`generated_nlp_loop`).

    Attributes:
        function: ``[x0; p; λ_x0; λ_g0] → [x; λ_x; λ_g; violation; stationarity; ‖∇f‖ scale;
            complementarity]`` (one column in, one column out).
        thread_safe: reentrant (:func:`reentrant` applied), so CasADi's thread map may run it.
    """

    function: cs.Function
    thread_safe: bool


def reentrant(source: str) -> str:
    """``source`` with the per-call data of sqpmethod (and of DAQP, and HPIPM's block tables) on the
    stack instead of their static slots, and no memory taken from those slots' pools for them: a
    pool's counters are shared by every thread, and its checkout is not atomic.

    Raises:
        ValueError: the source does not have exactly one sqpmethod data line, it has other static
            data, or DAQP's data is not free to move (:func:`_stack_safe`).
    """
    source = _HPIPM_BLOCKS.sub(r"\1\2", source)
    moved = [(kind, fn) for kind, fn in _STATIC_DATA.findall(source) if kind in _STACK_DATA]
    count = sum(kind == "casadi_sqpmethod_data" for kind, _ in moved)
    others = [ln.strip() for ln in re.findall(r"^\s*static struct [^;(]*;", source, re.M)
              if not any(kind in ln for kind, _ in moved)]
    if count != 1 or others:
        raise ValueError(f"unexpected generated sqpmethod: {count} sqpmethod data lines, other static data {others}")
    for kind, fn in moved:
        if not _stack_safe(source, kind):
            raise ValueError(f"unexpected generated {kind}: its init or free does more than nothing")
        source = source.replace(f"struct {kind}* d=&{fn}_mem[mem];",
                                f"struct {kind} d_call;\n  struct {kind}* d=&d_call;")
        # its callers take no memory from the pool: the data is each call's own
        source = re.sub(rf"mid = {fn}_checkout\(\);(\s*if \(mid<0\) return 1;)?\s*", "", source)
        source = re.sub(rf"\b{fn}\(([^;]*), mid\);", rf"{fn}(\1, 0);", source)
        source = re.sub(rf"\s*{fn}_release\(mid\);", "", source)
        if re.search(rf"\b{fn}_checkout\(\)|\b{fn}_release\(", source.replace(f"void {fn}_release(", "")):
            raise ValueError(f"unexpected generated {kind}: a call of {fn}'s pool this patch does not know")
    return source


def complete_hpipm_options(source: str) -> str:
    """``source`` with every generated HPIPM call's options first set to HPIPM's defaults for its mode.

    CasADi's generated call sets the options its interface knows, one field at a time, in a struct
    on the stack; the HPIPM of CasADi's wheel has five more (``dual_gap_max``, ``lam0_min``,
    ``t0_min``, ``t0_init``, ``update_fact_exit``), left as whatever the stack held: the answers
    changed from run to run (the first step of a point-mass plan ended 0.55 outside its initial
    condition). The interpreted plugin starts from ``d_ocp_qp_ipm_arg_set_default(mode, ...)`` and
    then sets the same fields, so after this patch both run HPIPM with the same options. A source
    without HPIPM comes back as it is.

    Raises:
        ValueError: an HPIPM call whose options are not set as this patch expects.
    """
    calls = len(re.findall(r"^\s*struct casadi_hpipm_prob p;", source, re.M))
    if not calls:
        return source
    first = re.compile(r"^(\s*)(p\.hpipm_options\.mu0 = [^;]*;)", re.M)
    modes = re.findall(r"^\s*p\.hpipm_options\.mode = (\d+);", source, re.M)
    if len(first.findall(source)) != calls or len(modes) != calls:
        raise ValueError(f"unexpected generated HPIPM call: {calls} problems, {len(modes)} option modes")
    it = iter(modes)
    return first.sub(lambda m: f"{m.group(1)}d_ocp_qp_ipm_arg_set_default((enum hpipm_mode) {next(it)}, "
                               f"&p.hpipm_options);\n{m.group(1)}{m.group(2)}", source)


def _stack_safe(source: str, kind: str) -> bool:
    """True when ``kind``'s data keeps nothing between calls: sqpmethod's, or one whose generated
    ``init_mem`` only returns 0 and whose ``free_mem`` is empty."""
    if kind == "casadi_sqpmethod_data":
        return True
    stem = kind[: -len("_data")]
    init = re.search(rf"int {stem}_init_mem\(struct {kind}\* d\) \{{\s*return 0;\s*\}}", source)
    free = re.search(rf"void {stem}_free_mem\(struct {kind}\* d\) \{{\s*\}}", source)
    return bool(init and free)


_LOCKS: Dict[str, threading.Lock] = {}
_LOCKS_GUARD = threading.Lock()


def lock_for(f: cs.Function) -> threading.Lock:
    """The one lock of generated function ``f`` in this process (its static memory is shared)."""
    with _LOCKS_GUARD:
        return _LOCKS.setdefault(f.name(), threading.Lock())


def kkt_checks(opt: Optimization) -> cs.Function:
    """``(x, p, λ_g, λ_x) → (violation, stationarity, ‖∇f‖ scale, complementarity)`` of the standard form.

    ``violation``: the scaled bound and constraint violation every solve is judged by;
    ``stationarity``: ``‖∇f + Jᵀλ_g + λ_x‖∞``, unscaled (see :class:`KKTTest`);
    ``complementarity``: the largest ``min(|λ|, distance to the bound it pushes against)``.
    """
    x, p = opt.x, opt.p
    lam_g, lam_x = cs.SX.sym("lam_g", opt.ng), cs.SX.sym("lam_x", opt.nx)
    r = cs.vertcat(x, opt.g)
    lo, up = cs.vertcat(opt.lbx, opt.lbg), cs.vertcat(opt.ubx, opt.ubg)
    violation = violation_measure(r, lo, up)
    grad_f = cs.gradient(opt.cost, x)
    grad_lag = grad_f + (cs.mtimes(cs.jacobian(opt.g, x).T, lam_g) if opt.ng else 0) + lam_x
    stationarity = finite_or_inf(cs.mmax(cs.fabs(grad_lag)), grad_lag)  # mmax drops a NaN
    grad_f_size = cs.fmax(1.0, cs.mmax(cs.fabs(grad_f)))
    lam = cs.vertcat(lam_x, lam_g)
    # a positive multiplier pushes against the upper bound, a negative one against the lower
    distance = cs.if_else(lam > 0, up - r, r - lo) / cs.fmax(1.0, cs.fabs(r))
    complementarity = finite_or_inf(cs.mmax(cs.vertcat(cs.SX(0), cs.fmin(cs.fabs(lam), distance))), lam)
    return cs.Function("optas_kkt_checks", [x, p, lam_g, lam_x],
                       [violation, stationarity, grad_f_size, complementarity])


class KKTTest(NamedTuple):
    """When the KKT measures of :func:`kkt_checks` confirm an answer.

    Attributes:
        absolute: compare the stationarity unscaled (sqpmethod's own test) rather than divided by
            ``max(1, ‖∇f‖∞)``.
        stationarity_tol: its bound (sqpmethod: its ``tol_du``).
        feasibility_tol: the bound of the violation and of the complementarity.
        real_time: the plugin takes real-time iterations: an answer the measures do not confirm is
            still the real-time answer when the loop ran (:meth:`real_time_answer`).
    """

    absolute: bool
    stationarity_tol: float
    feasibility_tol: float
    real_time: bool = False

    @classmethod
    def of(cls, kind: str, plugin: str, options: dict, feasibility_tol: float, real_time: bool = False) -> "KKTTest":
        """The test matching ``plugin``'s own convergence test, where known (``real_time``: the plugin
        takes real-time iterations)."""
        if kind == "nlp" and plugin == "sqpmethod":
            return cls(True, float(options.get("tol_du", 1e-6)), float(feasibility_tol), bool(real_time))
        return cls(False, STATIONARITY_TOL, float(feasibility_tol), bool(real_time))

    def real_time_answer(self, *measures: float) -> bool:
        """True when an unconfirmed answer of a loop that returned 0 stands as a real-time iteration:
        real-time steps, and its KKT ``measures`` (:func:`kkt_checks`) all finite, so that the answer,
        the constraints and the derivatives are defined there (the violation is infinite when a
        variable or row is not finite); its constraints are judged afterwards, by the violation, like
        any other answer's."""
        return self.real_time and all(math.isfinite(m) for m in measures)

    def real_time_answers(self, violation: np.ndarray, *measures: np.ndarray) -> np.ndarray:
        """Per entry of a batch: :meth:`real_time_answer`, and the answer within ``feasibility_tol`` (an
        entry that breaks a constraint is solved again alone, for the words of its failure)."""
        finite = np.isfinite(np.vstack([violation, *measures])).all(axis=0)
        answers: np.ndarray = self.real_time & finite & (violation <= self.feasibility_tol)
        return answers

    def confirmed(self, violation: Union[float, np.ndarray], stationarity: Union[float, np.ndarray],
                  size: Union[float, np.ndarray], complementarity: Union[float, np.ndarray]) -> Any:
        """True (a bool, or elementwise for arrays) where the answer is confirmed."""
        if not self.absolute:
            stationarity = stationarity / size
        return ((violation <= self.feasibility_tol) & (stationarity <= self.stationarity_tol)
                & (complementarity <= self.feasibility_tol))


def instruction_budget(nx: int, real_time: bool = False) -> int:
    """Problem-function instructions up to which a problem of ``nx`` variables gets a generated loop
    (``real_time``: solved by real-time iterations, a step or two per call, like a small problem)."""
    return MAX_INSTRUCTIONS_SMALL if nx <= SMALL_NX or real_time else MAX_INSTRUCTIONS


def generated_nlp_loop(opt: Optimization, plugin_name: str, make_plugin: Callable[[dict], cs.Function],
                       options: dict, order: Optional[StepOrder] = None,
                       real_time: bool = False) -> Optional[GeneratedLoop]:
    """The whole solve as a compiled library (:class:`GeneratedLoop`), or ``None`` where it is not
    generated (see the module docstring).

    Args:
        opt: the built problem.
        plugin_name: the nlpsol plugin.
        make_plugin: the plugin from the problem's SX functions (generated code cannot call a compiled
            library's functions).
        options: its options.
        order: the plugin sees the problem in this step order (HPIPM); the loop's input and output
            stay in the problem's order.
        real_time: the plugin takes real-time iterations (its budget: :func:`instruction_budget`).
    """
    if plugin_name not in GENERATED_LOOP_NLP:
        return None
    qpsol = options.get("qpsol", "qpoases")
    needs = plugin_build_needs(qpsol) if qpsol in GENERATED_QP else None
    if needs is None:  # not generated here, or its headers and library are missing
        return None
    extra_flags, libraries = needs
    # compiled derivative functions given as options are another library's: generated code cannot call them
    options = {k: v for k, v in options.items() if not isinstance(v, cs.Function)}
    plugin = make_plugin(dict(options, error_on_fail=False))
    instructions = 0
    for name in _PLUGIN_FUNCTIONS:
        try:
            instructions += plugin.get_function(name).n_instructions()
        except RuntimeError:
            continue  # not used with these options
    if instructions > instruction_budget(opt.nx, real_time):
        return None
    sizes = [opt.nx, opt.np, opt.nx, opt.ng]
    z = cs.MX.sym("z", sum(sizes))
    x0, p, lam_x0, lam_g0 = cs.vertsplit(z, np.cumsum([0] + sizes).tolist())
    lbx, ubx, lbg, ubg = opt.bounds_function()(p)
    if order is None:
        r = plugin(x0=x0, p=p, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg, lam_x0=lam_x0, lam_g0=lam_g0)
        x, lam_x, lam_g = r["x"], r["lam_x"], r["lam_g"]
    else:
        x, lam_x, lam_g = order.symbolic_call(plugin, x0, p, lbx, ubx, lbg, ubg, lam_x0, lam_g0)
    checks = kkt_checks(opt)(x, p, lam_g, lam_x)
    out = [cs.vertcat(x, lam_x, lam_g, *checks)]
    flags = nlp_flags(instructions)
    # named by its hash, options included: the lock of a library is found by the function's name
    name = ("optas_nlp_loop_"
            f"{function_hash(cs.Function('optas_nlp_loop', [z], out), flags, [options_key(options)])[:12]}")
    f = cs.Function(name, [z], out)
    flags = (*flags, *extra_flags, f"-DCASADI_MAX_NUM_THREADS={MAX_MEMORIES}")
    patches = ((lambda source: reentrant(complete_hpipm_options(source)), f"{PATCH_ID}, reentrant"),
               (complete_hpipm_options, f"{PATCH_ID}, locked"))
    for patch, patch_id in patches:
        with warnings.catch_warnings():
            warnings.simplefilter("error", RuntimeWarning)  # a failed compile falls back, it does not half-work
            try:
                compiled = compile_function(f, flags, patch=patch, patch_id=patch_id, libraries=libraries,
                                            plugin_options=options)
            except ValueError:
                continue  # not the source the patch expects: reentrant, next without it, used under a lock
            except (RuntimeError, RuntimeWarning):
                return None
        return GeneratedLoop(compiled, patch_id.endswith("reentrant")) if compiled is not f else None
    return None  # not even HPIPM's options could be completed: the interpreted plugin solves
