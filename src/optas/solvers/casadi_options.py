"""Default options of CasADi plugins: quiet, tight enough that solved means feasible, runnable here.

Each table maps a plugin name to options; :func:`plugin_options` merges them
*under* the user's options (the user's value wins, nested dicts such as
``{"osqp": {...}}`` merged key by key), so a plugin prints nothing in a
control loop unless asked, and a solution it calls solved holds its
constraints to about 1e-6 or better. Every entry was checked on this CasADi
build (printing measured at the file-descriptor level, violations on small
QPs and NLPs).
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import os
import sys
import threading
from pathlib import Path
from typing import Any, Callable, Dict, Iterator, Mapping, Optional, cast

import casadi as cs

from ..exceptions import UnknownOptionError, closest_names

#: options that silence a plugin's per-solve output
QUIET: Dict[str, dict] = {
    "ipopt": {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False},
    "sqpmethod": {"print_header": False, "print_iteration": False, "print_status": False, "print_time": False},
    "feasiblesqpmethod": {"print_header": False, "print_iteration": False, "print_status": False,
                          "print_time": False},
    "qrsqp": {"print_header": False, "print_iteration": False, "print_time": False},
    "blocksqp": {"print_header": False, "print_iteration": False, "print_maxit_reached": False,
                 "print_time": False},
    "fatrop": {"fatrop.print_level": 0, "print_time": False},
    "uno": {"uno.logger": "SILENT", "print_time": False},
    "bonmin": {"bonmin.sb": "yes", "bonmin.bb_log_level": 0, "bonmin.nlp_log_level": 0, "print_time": False},
    "qrqp": {"print_iter": False, "print_header": False, "print_info": False},
    "qpoases": {"printLevel": "none"},
    "osqp": {"osqp": {"verbose": False}},
    "highs": {"highs": {"output_flag": False}},
}

#: options that make a plugin's "solved" hold the constraints to ~1e-6 (its defaults do not)
TIGHT: Dict[str, dict] = {
    # OSQP's default eps (1e-3) leaves equalities off by ~1e-4 on a 3-variable QP; at 1e-8 they
    # hold to ~1e-8. Polishing stays off: OSQP 1.x prints "Polishing not needed" to stdout,
    # whatever `verbose` says, whenever no constraint is active.
    "osqp": {"osqp": {"eps_abs": 1e-8, "eps_rel": 1e-8}},
    # proxqp's default eps_abs (1e-3 relative to the data) leaves bounds off by ~4e-6
    "proxqp": {"proxqp": {"eps_abs": 1e-9}},
    # HPIPM's residual-based modes never exit on a QP without inequalities (they run to the iteration
    # limit and report it, with the answer right); its "speed_abs" mode stops on the barrier
    # parameter alone (at its default 1e-8: at 1e-10 it too ran to the limit there). That mode also
    # skips the multipliers of the dynamics rows (left at zero): an SQP over it then never saw its
    # dual residual fall and stopped at a tiny step, reported as a failure at the optimum
    "hpipm": {"hpipm": {"mode": "speed_abs", "comp_dual_sol_eq": True}},
    # alpaqa's default ALM tolerances leave inequalities off by ~2e-6
    "alpaqa": {"alpaqa": {"alm.tolerance": 1e-9, "alm.dual_tolerance": 1e-9}},
}

#: options a plugin needs to run on this CasADi build (see the project's environment notes)
RUNNABLE: Dict[str, dict] = {
    "blocksqp": {"linsol": "ldl"},  # its default linear solver (MA27) is not shipped
    # without a step order of its own ('auto' needs CasADi's Opti layout); CasADiSolver passes the
    # problem's step order as 'manual' where it has one (optas.stages)
    "fatrop": {"structure_detection": "none"},
    # The eigen-* convexifications give up after max_iter_eig Jacobi iterations (CasADi: 50), and the
    # solver then stops without a status: 20 of 100 arm-MPC cycles (14×14 stage blocks) at 50, none
    # at 1000. The cost is per iteration actually taken.
    "sqpmethod": {"max_iter_eig": 1000},
    "feasiblesqpmethod": {"max_iter_eig": 1000},
}

#: NLP plugins that solve a QP per iteration through a CasADi conic plugin, and their default one
INNER_QP_DEFAULT: Dict[str, str] = {"sqpmethod": "qpoases", "feasiblesqpmethod": "qpoases", "qrsqp": "qrqp",
                                    "scpgen": "qpoases"}


#: plugins whose ``return_status`` is a number, and what the numbers mean
STATUS_NAMES: Dict[str, Dict[int, str]] = {
    "daqp": {1: "optimal", 2: "soft optimal", -1: "primal infeasible", -2: "cycling detected",
             -3: "unbounded", -4: "iteration limit reached", -5: "nonconvex problem",
             -6: "initial working set overdetermined"},
    # HPIPM's hpipm_status enum
    "hpipm": {0: "success", 1: "maximum iterations reached", 2: "stopped at the minimum step length",
              3: "NaN in the solution", 4: "infeasible: inconsistent equality constraints"},
    # CasADi's fatrop interface reports 0 on success and 1 on every failure; fatrop's own reason is
    # its return flag (FATROP_FLAGS), which named_status prefers
    "fatrop": {0: "success", 1: "not solved"},
}

#: fatrop's return flags (``stats()["fatrop"]["return_flag"]``, its enum ``IpSolverReturnFlag``)
FATROP_FLAGS: Dict[int, str] = {0: "success", 1: "maximum iterations reached", 2: "stopped at a tiny step",
                                3: "stopped at an acceptable point", 4: "local infeasibility",
                                5: "feasible point found", 6: "diverging iterates", 7: "error in step computation",
                                8: "invalid option", 9: "internal error"}


#: plugins whose ``x`` is no iterate when they report infeasibility (OSQP returns a certificate, or
#: NaN's bit pattern read as a number): the seed is returned instead
NO_ITERATE_WHEN_INFEASIBLE = ("osqp",)


def named_status(plugin: str, stats: Mapping) -> Mapping:
    """``stats`` with a numeric ``return_status`` (or a number as text) replaced by its meaning
    (``daqp``: -1 → "primal infeasible"; fatrop: its own return flag's)."""
    inner = stats.get("fatrop") if plugin == "fatrop" else None
    flag = inner.get("return_flag") if isinstance(inner, Mapping) else None
    if isinstance(flag, int) and flag in FATROP_FLAGS:
        return dict(stats, return_status=f"{FATROP_FLAGS[flag]} (fatrop return flag {flag})")
    names = STATUS_NAMES.get(plugin)
    code = stats.get("return_status")
    if isinstance(code, str) and code.lstrip("-").isdigit():  # fatrop's: a number as text
        code = int(code)
    if names is not None and isinstance(code, (int, float)) and int(code) in names:
        stats = dict(stats, return_status=f"{names[int(code)]} ({int(code)})")
    return stats


#: return statuses that claim success (CasADi keeps the last one set when a plugin stops without one)
_CLAIMS_SUCCESS = ("Solve_Succeeded", "Solved_To_Acceptable_Level")


def plugin_stats(plugin: str, read: Callable[[], Mapping]) -> Dict:
    """The statistics of ``plugin``'s last call (``read()``), named (:func:`named_status`) and true.

    A plugin that stops because an evaluation inside it failed (sqpmethod's convexification, a
    derivative that returns an error) sets no status: CasADi then either keeps the previous call's
    ``return_status`` beside ``success: False``, or cannot build the statistics at all. Both become
    ``success: False`` with a ``return_status`` that says so, and what most likely failed.
    """
    try:
        stats = dict(read())
    except RuntimeError:  # "basic_string: construction from null": no status was ever set
        return {"success": False, "return_status": _no_status_text(plugin, {})}
    stats = dict(named_status(plugin, stats))
    if not stats.get("success", False) and str(stats.get("return_status", "")) in _CLAIMS_SUCCESS:
        stats["return_status"] = _no_status_text(plugin, stats)
    return stats


def _no_status_text(plugin: str, stats: Mapping) -> str:
    convexify, qp = stats.get("n_call_convexify"), stats.get("n_call_QP")
    if convexify is not None and qp is not None and convexify <= qp:
        where = "an evaluation inside it failed (a derivative of the problem returned an error)"
    else:  # the convexification ran last, or the counts are unknown
        where = ("an evaluation inside it failed, most likely the Hessian's convexification (its "
                 "eigenvalue decomposition did not converge: raise max_iter_eig)")
    return f"{plugin} stopped without a status: {where}"


def plugin_available(kind: str, name: str) -> bool:
    """Whether CasADi has the ``kind`` (``"nlp"`` or ``"qp"``) plugin ``name`` here (loadable now)."""
    try:
        return bool(cs.has_nlpsol(name) if kind == "nlp" else cs.has_conic(name))
    except Exception:  # a plugin whose library fails to load is as missing as one never built
        return False


def merge_under(defaults: dict, user: dict) -> dict:
    """``user`` over ``defaults``: the user's values win; dict values are merged one level down."""
    out = dict(defaults)
    for key, value in user.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = {**out[key], **value}
        else:
            out[key] = value
    return out


def plugin_options(name: str, user: dict) -> dict:
    """The options ``name`` is created with: runnable, tight and quiet defaults under ``user``'s.

    A plugin that solves QPs inside (sqpmethod, ...) gets its inner plugin's quiet defaults in
    ``qpsol_options`` and ``error_on_fail: False`` there, so that a failed inner QP is the outer
    solver's to handle (reported in its status) rather than an exception that makes CasADi
    print every input of the QP.
    """
    defaults = merge_under(merge_under(RUNNABLE.get(name, {}), TIGHT.get(name, {})), QUIET.get(name, {}))
    options = merge_under(defaults, user)
    if name in INNER_QP_DEFAULT:
        inner = options.get("qpsol", INNER_QP_DEFAULT[name])
        inner_defaults = merge_under(merge_under(QUIET.get(inner, {}), TIGHT.get(inner, {})), {"error_on_fail": False})
        options["qpsol_options"] = merge_under(inner_defaults, dict(options.get("qpsol_options", {})))
    return options


def without_unused_step_duals(options: dict, user: Mapping[str, Any]) -> dict:
    """sqpmethod's ``options`` for one real-time step per solve whose multipliers nobody keeps (no
    ``warm_start_duals``): HPIPM then skips those of the dynamics rows (``comp_dual_sol_eq``, which
    :data:`TIGHT` sets), 3–7 % of the benchmarks' arm-MPC cycle, unless ``user`` set it."""
    theirs = (user.get("qpsol_options") or {}).get("hpipm") or {}
    if options.get("qpsol") != "hpipm" or "comp_dual_sol_eq" in theirs:
        return options
    inner = dict(options["qpsol_options"])
    inner["hpipm"] = dict(inner.get("hpipm") or {}, comp_dual_sol_eq=False)
    return dict(options, qpsol_options=inner)


#: fatrop's options (its C API's ``fatrop_ocp_c_option_type`` knows each: tests/test_solvers.py), the
#: names a mistyped one is compared with
FATROP_OPTIONS = (
    "acceptable_iter", "alpha_min_frac", "alpha_red_factor", "barrier_tol_factor", "bound_frac",
    "bound_mult_reset_treshold", "bound_push", "compl_inf_tol", "constr_mult_reset_treshold", "constr_viol_tol",
    "delta", "delta_c_stripe", "delta_w0", "delta_wmin", "eta_phi", "filter_reset_trigger", "gamma_phi",
    "gamma_theta", "kappa_c", "kappa_soc", "kappa_wmin", "kappa_wplus", "kappa_wplusem", "lam_max",
    "linsol_diagnostic", "linsol_increased_accuracy", "linsol_it_ref", "linsol_lu_fact_tol",
    "linsol_perturbed_mode", "linsol_perturbed_mode_param", "max_filter_resets", "max_iter", "max_soc",
    "max_soft_resto_iters", "mu_allow_fast_monotone_decrease", "mu_init", "mu_linear_decrease_factor",
    "mu_superlinear_decrease_power", "obj_max_incr", "print_level", "resto_failure_feasibility_treshold",
    "s_phi", "s_theta", "soft_rest_pd_error_reduction_factor", "tau_min", "theta_max", "theta_max_fact",
    "theta_min", "theta_min_fact", "tiny_step_tol", "tiny_step_y_tol", "tol", "tol_acceptable", "tolerance",
    "watchdog_shortened_iter_trigger", "watchdog_trial_iter_max",
)


#: the HPIPM options CasADi's interface takes (inside ``{"hpipm": {...}}``; tests/test_solvers.py
#: checks each), the names a mistyped one is compared with
HPIPM_OPTIONS = (
    "abs_form", "alpha_min", "comp_dual_sol_eq", "comp_res_exit", "cond_pred_corr", "iter_max", "itref_corr_max",
    "itref_pred_max", "lam_min", "lq_fact", "mode", "mu0", "pred_corr", "reg_prim", "res_b_max", "res_d_max",
    "res_g_max", "res_m_max", "stat_max", "t_min", "warm_start",
)


def check_hpipm_options(options: Mapping[str, Any]) -> None:
    """Refuse an HPIPM option CasADi's interface does not take (``options["hpipm"]``), with the nearest
    ones: CasADi's own refusal names none ("Unknown option.").

    Raises:
        UnknownOptionError: naming the option and the nearest ones.
    """
    for name in dict(options.get("hpipm") or {}):
        if name not in HPIPM_OPTIONS:
            raise UnknownOptionError(f"HPIPM has no option {name!r}; nearest: "
                                     f"{closest_names(name, HPIPM_OPTIONS)} ({len(HPIPM_OPTIONS)} options in all)")


@functools.cache
def _fatrop_option_type() -> Optional[Callable[[bytes], int]]:
    """fatrop's ``fatrop_ocp_c_option_type`` (name → its type, -1 when fatrop has no such option), from
    the library CasADi's fatrop plugin loads; ``None`` where it is not there."""
    path = Path(cs.__file__).parent / "libfatrop.so"
    if not path.exists():
        return None
    try:
        kind = ctypes.CDLL(str(path)).fatrop_ocp_c_option_type
    except (OSError, AttributeError):
        return None
    kind.argtypes, kind.restype = [ctypes.c_char_p], ctypes.c_int
    return cast(Callable[[bytes], int], kind)


def check_fatrop_options(options: Mapping[str, Any]) -> None:
    """Refuse, at setup, an option fatrop does not have (in ``options["fatrop"]`` or as ``"fatrop.<name>"``).

    CasADi hands fatrop its options at every solve, and an unknown one fails that solve: under
    ``"auto"`` the rescue (IPOPT) then solved every cycle, the option never applied.

    Raises:
        UnknownOptionError: naming the option and fatrop's nearest ones.
    """
    kind = _fatrop_option_type()
    if kind is None:
        return
    names = list(dict(options.get("fatrop") or {}))
    names += [key.split(".", 1)[1] for key in options if key.startswith("fatrop.")]
    for name in names:
        if kind(str(name).encode()) < 0:
            raise UnknownOptionError(f"fatrop has no option {name!r}; nearest: "
                                     f"{closest_names(name, FATROP_OPTIONS)} ({len(FATROP_OPTIONS)} options in all)")


#: held by the thread inside native_stdout_silenced
_SILENCING = threading.RLock()


@contextlib.contextmanager
def native_stdout_silenced() -> Iterator[None]:
    """Send standard output to /dev/null for the block, both C's and Python's.

    For creating plugins only: some print a licence banner whenever their memory is
    initialised (qpOASES, inside sqpmethod and blocksqp too), whatever their options say.
    CasADi's Python module sends its plugins' printing to ``sys.stdout``, C libraries write to
    file descriptor 1; both are covered. ``sys.stdout`` is flushed first so nothing of the
    caller's is lost. One thread at a time (both are process-wide: two threads' blocks overlapping
    would leave ``sys.stdout`` on a closed file); a thread may nest blocks.
    """
    with _SILENCING:
        try:
            fd = sys.__stdout__.fileno() if sys.__stdout__ is not None else 1
        except (AttributeError, OSError, ValueError):  # no real stdout (embedded interpreters)
            yield
            return
        sys.stdout.flush()
        libc = ctypes.CDLL(None)
        libc.fflush(None)
        saved = os.dup(fd)
        try:
            with open(os.devnull, "w") as devnull, contextlib.redirect_stdout(devnull):
                os.dup2(devnull.fileno(), fd)
                try:
                    yield
                finally:
                    libc.fflush(None)  # what the block left in C's buffers goes to /dev/null too
                    os.dup2(saved, fd)
        finally:
            os.close(saved)
