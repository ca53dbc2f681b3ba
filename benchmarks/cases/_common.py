"""Helpers shared by the benchmark case scripts.

The case scripts import only the public ``optas`` API, so that the same
script runs both on this project's package and on the published ``pyoptas``
package (which has the same import name and lives in its own virtual
environment).  Nothing here may reach into ``optas`` internals.

Every case script writes one JSON object:

    {"case": ..., "status": "ok" | "n/a" | "error", "reason": ...,
     "env": {...}, "config": {...}, ...raw timings and metrics...}

"n/a" means the requested configuration does not exist in the optas package
the script runs under (for example the project's compiled "fast" solver under
the published package).  The harness (``benchmarks/run.py``) shows it as n/a.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import sys
import time
import traceback
from pathlib import Path

# The project root is two levels above this file (benchmarks/cases/_common.py).
PROJECT_ROOT = Path(__file__).resolve().parents[2]


def _shipped_kuka() -> Path:
    """The KUKA LWR 4 optas ships: from ``optas.robots``, or (under the published package, which
    has no ``optas.robots``) the same file in this checkout."""
    try:
        from optas.robots import path
    except ImportError:
        return PROJECT_ROOT / "src" / "optas" / "robots" / "kuka_lwr.urdf"
    return Path(path("kuka_lwr"))


KUKA_URDF = Path(os.environ.get("OPTAS_BENCH_URDF") or _shipped_kuka())
KUKA_EE = "end_effector_ball"
KUKA_BASE = "lwr_arm_0_link"
KUKA_Q0_DEG = [0.0, 30.0, 0.0, -90.0, 0.0, -30.0, 0.0]


class NotAvailable(Exception):
    """The requested configuration does not exist in this optas package."""


# --------------------------------------------------------------------------
# Solvers
# --------------------------------------------------------------------------

IPOPT_QUIET = {
    "ipopt.print_level": 0,
    "ipopt.sb": "yes",
    "print_time": 0,
}

SQP_QUIET = {
    "qpsol": "qrqp",
    "qpsol_options": {"print_iter": False, "print_header": False, "error_on_fail": False},
    "print_iteration": False,
    "print_header": False,
    "print_status": False,
    "print_time": False,
    "error_on_fail": False,
}

# ---- HOOK: the fastest configuration this project offers -----------------
# ``--solver fast`` is ``CasADiSolver(opt).setup("auto")``: the project picks plugin, options,
# fast path and compiling from the built problem (optas.solvers.auto), as a user's script does.
# To try another configuration without editing, set OPTAS_BENCH_FAST to JSON:
#   {"class": "CasADiSolver", "setup_args": ["sqpmethod", {...}], "setup_kwargs": {"fast": true}}
# (a dict of such entries keyed by case name or "qp"/"nlp" also works). Under a package that does
# not accept it (the published pyoptas has neither "auto" nor the fast path), the case is reported
# as "n/a" with the error text, never as a crash.


def fast_config() -> dict | None:
    env = os.environ.get("OPTAS_BENCH_FAST")
    return json.loads(env) if env else None


def make_solver(optas, opt, name: str, ipopt_options: dict | None = None, case: str | None = None):
    """Build and set up a solver for the built problem ``opt``.

    Returns ``(solver, description)``.  Raises NotAvailable when the
    configuration does not exist in the running optas package.
    """
    if name == "slsqp":
        return optas.ScipyMinimizeSolver(opt).setup("SLSQP"), "ScipyMinimizeSolver SLSQP"
    if name == "ipopt":
        opts = dict(IPOPT_QUIET)
        opts.update(ipopt_options or {})
        return optas.CasADiSolver(opt).setup("ipopt", opts), "CasADiSolver ipopt"
    if name == "sqpmethod":
        return (
            optas.CasADiSolver(opt).setup("sqpmethod", SQP_QUIET),
            "CasADiSolver sqpmethod/qrqp",
        )
    if name == "ipopt-compiled":  # issue 16: compile=True on a long plan
        opts = dict(IPOPT_QUIET)
        opts.update(ipopt_options or {})
        try:
            solver = optas.CasADiSolver(opt).setup("ipopt", opts, fast=True, compile=True)
        except TypeError as e:  # the published package has no fast path
            raise NotAvailable(f"setup(..., fast=True, compile=True) not accepted: {e}") from e
        return solver, "CasADiSolver ipopt, fast path, compiled"
    if name in ("fatrop", "fatrop-compiled"):  # the problem in step order for fatrop's Riccati recursion
        compile_ = name == "fatrop-compiled"
        try:
            solver = optas.CasADiSolver(opt).setup("fatrop", fast=True, compile=compile_)
        except TypeError as e:  # the published package has no fast path
            raise NotAvailable(f"setup('fatrop', fast=True, compile={compile_}) not accepted: {e}") from e
        return solver, f"CasADiSolver fatrop, fast path{', compiled' if compile_ else ''}, steps: " \
                       f"{getattr(solver, 'stage_structure', '?')}"
    if name == "fast" and fast_config() is None:
        name = "auto"
    if name in ("auto", "auto-rti"):
        extra = {"real_time_iterations": 1} if name == "auto-rti" else {}
        try:
            solver = optas.CasADiSolver(opt).setup("auto", **extra)
        except (ValueError, ImportError, TypeError, RuntimeError) as e:  # the published package has no "auto"
            raise NotAvailable(f"setup('auto', **{extra}) not accepted: {type(e).__name__}: {e}") from e
        return solver, f"auto: {solver.picked}" + (", one real-time SQP step per cycle" if extra else "")
    if name == "fast":
        cfg = fast_config() or {}
        if case is not None and case in cfg:
            cfg = cfg[case]
        elif "qp" in cfg:
            is_qp = getattr(opt, "is_cost_quadratic", lambda: False)() and \
                getattr(opt, "is_constraints_linear", lambda: False)()
            cfg = cfg["qp" if is_qp else "nlp"]
        cls = getattr(optas, cfg["class"], None)
        if cls is None:
            raise NotAvailable(f"optas has no solver class {cfg['class']!r}")
        try:
            solver = cls(opt).setup(*cfg.get("setup_args", []), **cfg.get("setup_kwargs", {}))
        except (TypeError, ValueError, KeyError, RuntimeError, NotImplementedError) as e:
            raise NotAvailable(
                f"fast configuration ({cfg['class']}.setup{tuple(cfg.get('setup_args', []))[:1]}, "
                f"{cfg.get('setup_kwargs', {})}) not accepted: {type(e).__name__}: {e}"
            ) from e
        return solver, f"fast: {json.dumps(cfg)}"
    raise SystemExit(f"unknown solver {name!r}")


def iterations(solver):
    try:
        return int(solver.number_of_iterations())
    except Exception:  # not every solver/package reports it
        return None


# --------------------------------------------------------------------------
# Environment, memory, output
# --------------------------------------------------------------------------


def maxrss_mb() -> float:
    """Peak resident set size of this process so far, in MiB (Linux: KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def env_info() -> dict:
    info = {
        "python": sys.version.split()[0],
        "executable": sys.executable,
        "platform": platform.platform(),
        "affinity": sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
        "loadavg": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
        "openblas_env": {k: v for k, v in os.environ.items() if k.startswith("OPENBLAS")},
    }
    try:
        import optas

        info["optas_file"] = getattr(optas, "__file__", None)
        info["optas_version"] = getattr(optas, "__version__", None)
        try:
            from importlib.metadata import version

            try:
                info["dist"] = "pyoptas " + version("pyoptas")
            except Exception:
                info["dist"] = "optas " + version("optas")
        except Exception:
            pass
    except Exception as e:  # pragma: no cover
        info["optas_error"] = repr(e)
    for mod in ("casadi", "numpy", "scipy"):
        try:
            info[mod] = __import__(mod).__version__
        except Exception:
            pass
    return info


def base_parser(description: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--json", help="write the raw results to this JSON file")
    return p


def run_case(case: str, args, body) -> int:
    """Run ``body(args) -> dict`` and write its JSON; n/a and errors too."""
    t0 = time.perf_counter()
    out = {"case": case, "config": {k: v for k, v in vars(args).items() if k != "json"}}
    code = 0
    try:
        out.update(body(args))
        out.setdefault("status", "ok")
    except NotAvailable as e:
        out.update(status="n/a", reason=str(e))
    except Exception as e:
        out.update(status="error", reason=f"{type(e).__name__}: {e}", traceback=traceback.format_exc())
        code = 1
    out["env"] = env_info()
    out["wall_total_s"] = time.perf_counter() - t0
    out["maxrss_mb"] = maxrss_mb()
    text = json.dumps(out, indent=1)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(text)
    else:
        summary = {k: v for k, v in out.items() if not isinstance(v, list)}
        print(json.dumps(summary, indent=1))
    if out["status"] == "error":
        print(out.get("traceback", out["reason"]), file=sys.stderr)
    return code
