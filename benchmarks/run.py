#!/usr/bin/env python3
"""Run every benchmark case, under this project's optas and the published one.

    python benchmarks/run.py                 # everything (about 10 minutes)
    python benchmarks/run.py --quick         # smoke test, well under a minute or two
    python benchmarks/run.py --only fig8     # case groups (fig8, tracik, long_horizon, mpc, arm_mpc)
    python benchmarks/run.py --no-published  # ours (and TracIK) only
    python benchmarks/run.py --report-only   # re-print the tables/plots from saved JSONs

Each case is a script in benchmarks/cases/ that uses only the public optas
API; it is run in a subprocess pinned to one core (``taskset -c 0``) by:
  ours       the project's virtualenv (.venv/bin/python, else this interpreter)
  published  benchmarks/.venv-published (created on first use with
             ``python -m venv`` + ``pip install pyoptas pytracik``; it is big,
             about 1.3 GB, because pyoptas pulls VTK)
Raw JSONs go to benchmarks/results/raw/<impl>/, plots (PNG) and summary.md to
benchmarks/results/ (with --quick: benchmarks/results/quick/).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
CASES = HERE / "cases"
RESULTS = HERE / "results"
PUB_VENV = HERE / ".venv-published"
OURS_VENV = ROOT / ".venv"

GROUPS = ("fig8", "tracik", "long_horizon", "mpc", "arm_mpc", "collision")
FIG8_SOLVERS = ("slsqp", "ipopt", "sqpmethod", "fast")
LH_SOLVERS = ("ipopt",)  # the compiled fast path pays minutes of C compile for long horizons
MPC_SOLVERS = ("ipopt", "sqpmethod", "fast")
# fast = setup("auto"); auto-rti: setup("auto", real_time_iterations=1); the published package runs IPOPT only
ARM_MPC_SOLVERS = ("ipopt", "fast", "auto-rti")
#: rounds of the long-horizon cases behind issue 16's ratios and fits (T = 200 for both packages, every
#: T of ours; one case process each, the repeated cases in turn; their phase times are the medians): a
#: single run of a 0.5 s build and setup moved by ±15 % with this machine's minute
LH_ROUNDS = 3
#: issue 16: compile=True on a T = 200 plan finishes compiling within this
COMPILE_BUDGET_S = 20.0


# --------------------------------------------------------------------------
# Interpreters
# --------------------------------------------------------------------------


def venv_python(venv: Path) -> Path:
    return venv / "bin" / "python"


def ours_python() -> str:
    p = venv_python(OURS_VENV)
    return str(p) if p.exists() else sys.executable


def has_module(python: str, code: str) -> bool:
    r = subprocess.run([python, "-c", code], capture_output=True, text=True)
    return r.returncode == 0


def ensure_published_venv() -> str | None:
    py = venv_python(PUB_VENV)
    if py.exists() and has_module(str(py), "import importlib.metadata as m; m.version('pyoptas')"):
        if not has_module(str(py), "import trac_ik"):
            subprocess.run([str(py), "-m", "pip", "install", "-q", "pytracik"], check=False)
        return str(py)
    print(f"* creating the published-package venv in {PUB_VENV.relative_to(ROOT)} "
          "(pip install pyoptas pytracik; ~1.3 GB, a few minutes) ...", flush=True)
    base = getattr(sys, "_base_executable", None) or shutil.which("python3") or sys.executable
    if not py.exists():
        subprocess.run([base, "-m", "venv", str(PUB_VENV)], check=True)
    r = subprocess.run([str(py), "-m", "pip", "install", "-q", "pyoptas", "pytracik"])
    if r.returncode != 0:
        print("  ! pip install pyoptas failed; skipping the published package", flush=True)
        return None
    return str(py)


def ensure_tracik(python: str) -> None:
    if not has_module(python, "import trac_ik"):
        print(f"* installing pytracik into {python} (the 'bench' extra)", flush=True)
        subprocess.run([python, "-m", "pip", "install", "-q", "pytracik"], check=False)


# --------------------------------------------------------------------------
# Jobs
# --------------------------------------------------------------------------


def plan(args) -> list[dict]:
    quick = args.quick
    cycles = args.cycles or (50 if quick else 2000)
    mpc_cycles = args.mpc_cycles or (30 if quick else 300)
    Ts = [int(t) for t in args.T.split(",")] if args.T else ([10, 20] if quick else [50, 100, 200, 400])
    impls = ["ours"] + ([] if args.no_published else ["published"])
    only = set(args.only.split(",")) if args.only else set(GROUPS)
    bad = only - set(GROUPS)
    if bad:
        raise SystemExit(f"--only: unknown case group(s) {sorted(bad)}; choose from {GROUPS}")
    jobs = []
    if "fig8" in only:
        for manip in (0, 1):
            for s in FIG8_SOLVERS:
                for impl in impls:
                    jobs.append(dict(group="fig8", key=f"fig8_{s}_manip{manip}", impl=impl,
                                     script="fig8_ik.py",
                                     argv=["--solver", s, "--manip", str(manip), "--cycles", str(cycles)]))
        for manip in (0, 1):  # the fastest configuration with optas.DM seed and parameters (issue 16, item 4)
            jobs.append(dict(group="fig8", key=f"fig8_fastdm_manip{manip}", impl="ours", script="fig8_ik.py",
                             argv=["--solver", "fast", "--manip", str(manip), "--cycles", str(cycles),
                                   "--inputs", "dm"]))
    if "tracik" in only:
        jobs.append(dict(group="tracik", key="fig8_tracik", impl="tracik", script="fig8_tracik.py",
                         argv=["--cycles", str(cycles)]))
        for manip in (0, 1):  # ours and TracIK interleaved in one process: the paired ratios of issue 16
            jobs.append(dict(group="tracik", key=f"fig8_paired_manip{manip}", impl="ours", script="fig8_paired.py",
                             argv=["--manip", str(manip), "--cycles", str(cycles)]))
    if "long_horizon" in only:
        for s in LH_SOLVERS:
            for T in Ts:
                for impl in impls:
                    jobs.append(dict(group="long_horizon", key=f"lh_{s}_T{T}", impl=impl,
                                     script="long_horizon.py", argv=["--solver", s, "--T", str(T)],
                                     repeat=LH_ROUNDS if T == 200 and not quick else 1))
        # issue 16, item 3: setup("auto") up to T = 800 (linear in T), and compile=True at T = 200, whose 20 s
        # compile budget gets a timeout of its own. "auto" compiles a long plan (cached on disk): its rows are
        # timed with the library cached, as every run after a machine's first; the first use is a row of its own
        for T in Ts + ([] if quick or args.T else [800]):
            jobs.append(dict(group="long_horizon", key=f"lh_fast_T{T}", impl="ours", script="long_horizon.py",
                             argv=["--solver", "fast", "--T", str(T)], warm_cache=True,
                             repeat=1 if quick else LH_ROUNDS))
        if 200 in Ts:
            jobs.append(dict(group="long_horizon", key="lh_fast-cold_T200", impl="ours", script="long_horizon.py",
                             argv=["--solver", "fast", "--T", "200"], timeout=COMPILE_BUDGET_S * 6,
                             cold_compile=True))
        if 200 in Ts:  # fatrop on the problem in step order (optas.stages): routes, beside the targets
            jobs.append(dict(group="long_horizon", key="lh_fatrop_T200", impl="ours", script="long_horizon.py",
                             argv=["--solver", "fatrop", "--T", "200"]))
            if not quick:  # and compiled as mapped step functions (optas.stage_functions), from an empty cache
                jobs.append(dict(group="long_horizon", key="lh_fatrop-compiled_T200", impl="ours",
                                 script="long_horizon.py", argv=["--solver", "fatrop-compiled", "--T", "200"],
                                 timeout=COMPILE_BUDGET_S * 6, cold_compile=True))
        if not quick and 200 in Ts:
            jobs.append(dict(group="long_horizon", key="lh_ipopt-compiled_T200", impl="ours",
                             script="long_horizon.py", argv=["--solver", "ipopt-compiled", "--T", "200"],
                             timeout=COMPILE_BUDGET_S * 6, cold_compile=True))
    if "mpc" in only:
        for s in MPC_SOLVERS:
            for impl in impls:
                jobs.append(dict(group="mpc", key=f"mpc_{s}", impl=impl, script="mpc_point_mass.py",
                                 argv=["--solver", s, "--cycles", str(mpc_cycles)]))
    if "arm_mpc" in only:
        for s in ARM_MPC_SOLVERS:
            for impl in (impls if s == "ipopt" else ["ours"]):
                jobs.append(dict(group="arm_mpc", key=f"arm_mpc_{s}", impl=impl, script="arm_mpc.py",
                                 argv=["--solver", s, "--cycles", str(args.arm_cycles or (20 if quick else 200))]))
        # the real-time iteration over HPIPM and over qrqp, interleaved in one process
        jobs.append(dict(group="arm_mpc", key="arm_mpc_paired", impl="ours", script="arm_mpc_paired.py",
                         argv=["--cycles", str(args.arm_cycles or (20 if quick else 300))]))
    if "collision" in only:  # issue 29: optas beside Drake (SNOPT, IPOPT) in one process, judged by coal
        jobs.append(dict(group="collision", key="collision_ik", impl="ours", script="collision_ik.py",
                         argv=["--quick"] if quick else [], warm_cache=True))
        jobs.append(dict(group="collision", key="collision_plan", impl="ours", script="collision_plan.py",
                         argv=["--quick"] if quick else []))
        jobs.append(dict(group="collision", key="collision_cloud", impl="ours", script="collision_cloud.py",
                         argv=["--quick"] if quick else []))
    return jobs


def json_path(job) -> Path:
    return RESULTS / "raw" / job["impl"] / f"{job['key']}.json"


def run_jobs(jobs, pythons, args) -> None:
    taskset = shutil.which("taskset")
    if not taskset:
        print("! taskset not found: timings are NOT pinned to one core", flush=True)
    env = dict(os.environ)
    env["MPLBACKEND"] = "Agg"
    env.setdefault("PYTHONWARNINGS", "ignore")
    n = len(jobs)
    t_all = time.perf_counter()
    for i, job in enumerate(jobs, 1):
        out = json_path(job)
        out.parent.mkdir(parents=True, exist_ok=True)
        print(f"[{i:>2}/{n}] {job['key']:<24} {job['impl']:<9}", end=" ", flush=True)
        run_case(job, out, pythons, args, env, taskset)
    # jobs with "repeat": further rounds, the repeated jobs in turn, so that drift falls on each alike;
    # their phase times are then the median over the rounds (merge_repeats)
    repeated = [job for job in jobs if job.get("repeat", 1) > 1]
    for r in range(1, max([job["repeat"] for job in repeated] or [1])):
        for job in repeated:
            if r < job["repeat"]:
                print(f"[round {r + 1}] {job['key']:<24} {job['impl']:<9}", end=" ", flush=True)
                run_case(job, json_path(job).with_suffix(f".round{r + 1}.json"), pythons, args, env, taskset)
    for job in repeated:
        merge_repeats(json_path(job), job["repeat"])
    print(f"all cases: {time.perf_counter() - t_all:.0f} s", flush=True)


def run_case(job: dict, out: Path, pythons: dict, args, env: dict, taskset: str | None) -> None:
    """One case process for ``job``, its JSON written to ``out`` (an error JSON when it fails)."""
    py = pythons[job["impl"]]
    cmd = ([taskset, "-c", str(args.core)] if taskset else []) + [
        py, str(CASES / job["script"]), *job["argv"], "--json", str(out)]
    t0 = time.perf_counter()
    if out.exists():
        out.unlink()
    limit = job.get("timeout", args.timeout)
    # its own process group: a timeout kills the case and its children (gcc), which would otherwise
    # keep a core busy under every later case
    job_env = env
    cold = None
    if job.get("cold_compile"):  # a compile budget is measured from an empty cache, never a warm one
        cold = tempfile.TemporaryDirectory(prefix="optas_cold_cache_")
        job_env = dict(env, OPTAS_CACHE_DIR=cold.name)
    if job.get("warm_cache"):  # an untimed run first, which compiles what is not cached yet
        try:
            subprocess.run(cmd[:-2] + ["--json", str(out.with_suffix(".warmup.json"))], capture_output=True,
                           env=job_env, cwd=ROOT, timeout=limit)
        except subprocess.TimeoutExpired:
            pass  # the timed run below meets the same limit and reports it
        out.with_suffix(".warmup.json").unlink(missing_ok=True)
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=job_env,
                            cwd=ROOT, start_new_session=True)
    try:
        _, err = proc.communicate(timeout=limit)
        code = proc.returncode
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        code, err = "timeout", f"timed out after {limit} s"
        out.write_text(json.dumps({"case": job["key"], "status": "error", "reason": err}))
    dt = time.perf_counter() - t0
    if cold is not None:
        cold.cleanup()
    status = "?"
    if out.exists():
        d = json.loads(out.read_text())
        status = d.get("status", "?")
        if status != "ok":
            status += f" ({d.get('reason', '')[:90]})"
    else:
        status = f"error (exit {code}, no JSON): {err.strip().splitlines()[-1] if err.strip() else ''}"
        out.write_text(json.dumps({"case": job["key"], "status": "error", "reason": status}))
    print(f"{dt:7.1f} s  {status}", flush=True)


#: fields of a long-horizon JSON that merge_repeats takes the median of
PHASES = ("build_s", "setup_s", "solve_s", "build_cpu_s", "setup_cpu_s", "solve_cpu_s")


def merge_repeats(out: Path, rounds: int) -> None:
    """Fold the rounds of a repeated case into ``out``: its phase times the median over the rounds that
    ran (each round's own kept as ``<phase>_rounds``), solved only where every round solved."""
    paths = [out] + [out.with_suffix(f".round{r}.json") for r in range(2, rounds + 1)]
    runs = [json.loads(p.read_text()) for p in paths if p.exists()]
    for p in paths[1:]:
        p.unlink(missing_ok=True)
    ok = [d for d in runs if d.get("status") == "ok"]
    if not ok:
        return
    merged = dict(ok[0])
    for key in PHASES:
        if all(key in d for d in ok):
            values = [d[key] for d in ok]
            merged[key], merged[f"{key}_rounds"] = statistics.median(values), values
    merged["did_solve"] = all(d.get("did_solve", True) for d in ok)
    merged["rounds"] = len(ok)
    out.write_text(json.dumps(merged))


# --------------------------------------------------------------------------
# Report
# --------------------------------------------------------------------------


CLOCK = "cpu"  # "cpu": time.process_time of the case process; "wall": time.perf_counter


def cyc(d):
    """Per-cycle times [s] of a JSON for the chosen clock."""
    if CLOCK == "cpu" and "cycle_cpu_s" in d:
        return d["cycle_cpu_s"]
    return d["cycle_s"]


def phase(d, what):
    """build/setup/solve time [s] of a long-horizon JSON for the chosen clock."""
    if CLOCK == "cpu" and f"{what}_cpu_s" in d:
        return d[f"{what}_cpu_s"]
    return d[f"{what}_s"]


ALLOWED: set | None = None  # (impl, key) pairs of this run; others are not reported


def load(impl, key):
    if ALLOWED is not None and (impl, key) not in ALLOWED:
        return None
    p = RESULTS / "raw" / impl / f"{key}.json"
    if not p.exists():
        return None
    return json.loads(p.read_text())


def stats_ms(d):
    import numpy as np

    c = np.asarray(cyc(d)) * 1e3
    return {"median": float(np.median(c)), "mean": float(c.mean()), "std": float(c.std()),
            "p95": float(np.percentile(c, 95)), "p99": float(np.percentile(c, 99)), "n": int(c.size)}


def cell(d, what):
    """Formatted cell for a per-cycle JSON: n/a, error, or the statistic."""
    if d is None:
        return "-"
    if d.get("status") == "n/a":
        return "n/a"
    if d.get("status") != "ok":
        return "error"
    s = stats_ms(d)
    return f"{s[what]:.3f}" if s[what] < 100 else f"{s[what]:.1f}"


def ratio(dp, do, what):
    if not (dp and do and dp.get("status") == "ok" and do.get("status") == "ok"):
        return "-"
    return f"{stats_ms(dp)[what] / stats_ms(do)[what]:.2f}x"


def solved_cell(d):
    if not d or d.get("status") != "ok":
        return "-"
    s = d["solved"]
    return f"{100.0 * sum(s) / len(s):.1f}%"


def err_cell(d, key="pos_err_m", scale=1e3):
    if not d or d.get("status") != "ok":
        return "-"
    import numpy as np

    return f"{float(np.max(d[key])) * scale:.2f}"


def table(rows, header) -> str:
    w = [max(len(str(r[i])) for r in [header] + rows) for i in range(len(header))]

    def line(r):
        return "  ".join(str(x).rjust(w[i]) if i else str(x).ljust(w[i]) for i, x in enumerate(r))

    sep = "  ".join("-" * x for x in w)
    return "\n".join([line(header), sep] + [line(r) for r in rows])


def md_table(rows, header) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(str(x) for x in r) + " |" for r in rows]
    return "\n".join(out)


def fit_exponent(Ts, ys):
    """Least-squares slope of log(y) against log(T): y ~ T^k."""
    import numpy as np

    pts = [(t, y) for t, y in zip(Ts, ys) if y and y > 0]
    if len(pts) < 2:
        return None
    x = np.log([p[0] for p in pts])
    y = np.log([p[1] for p in pts])
    return float(np.polyfit(x, y, 1)[0])


def long_horizon_targets() -> list[list[str]]:
    """Issue 16's long-horizon rows: T = 200 against the published IPOPT, T = 800 linear, compiling T = 200."""
    rows: list[list[str]] = []

    def ok(d):
        return d is not None and d.get("status") == "ok"

    pub, ours = load("published", "lh_ipopt_T200"), load("ours", "lh_fast_T200")
    if ok(pub) and ok(ours):
        r_bs = (phase(pub, "build") + phase(pub, "setup")) / (phase(ours, "build") + phase(ours, "setup"))
        r_solve = phase(pub, "solve") / phase(ours, "solve")
        rounds = min(ours.get("rounds", 1), pub.get("rounds", 1))
        medians = f" (median of {rounds} rounds)" if rounds > 1 else ""
        rows.append([f"long horizon T=200 auto: build + setup >= 10x the published IPOPT (library cached){medians}",
                     f"{r_bs:.1f}x", "yes" if r_bs >= 10 else "NO"])
        cold = load("ours", "lh_fast-cold_T200")
        if ok(cold):  # wall clock for both: the first use's compile runs in gcc, outside the case's CPU clock
            first = cold["build_s"] + cold["setup_s"]
            rows.append(["(first use) long horizon T=200 auto, empty cache: build + setup, wall",
                         f"{first:.1f} s ({(pub['build_s'] + pub['setup_s']) / first:.1f}x the published)", "—"])
        rows.append([f"long horizon T=200 auto: solve >= 20x the published IPOPT{medians}",
                     f"{r_solve:.1f}x", "yes" if r_solve >= 20 else "NO"])
        if "cost" in pub and "cost" in ours:
            rel = abs(ours["cost"] - pub["cost"]) / max(abs(pub["cost"]), 1e-12)
            same = rel <= 0.01 and ours["did_solve"]
            rows.append(["long horizon T=200 auto: the same optimum (cost within 1 %)",
                         f"{ours['cost']:.5g} / {pub['cost']:.5g}", "yes" if same else "NO"])
    fat = load("ours", "lh_fatrop_T200")
    if ok(pub) and ok(fat):
        r_solve = phase(pub, "solve") / phase(fat, "solve")
        rel = abs(fat["cost"] - pub["cost"]) / max(abs(pub["cost"]), 1e-12)
        rows.append(["(route) long horizon T=200 fatrop in step order: solve vs the published IPOPT, same optimum",
                     f"{r_solve:.1f}x, cost {fat['cost']:.5g}", "yes" if rel <= 0.01 and fat["did_solve"] else "NO"])
    fast: list = []
    for T in (50, 100, 200, 400, 800):
        d = load("ours", f"lh_fast_T{T}")
        if ok(d):
            fast.append((T, d))
    if fast and fast[-1][0] == 800:
        d800 = fast[-1][1]
        rows.append(["long horizon T=800 auto: builds and solves", "solved" if d800["did_solve"] else "not solved",
                     "yes" if d800["did_solve"] else "NO"])
        Ts = [T for T, _ in fast]
        ks = [fit_exponent(Ts, [phase(d, w) for _, d in fast]) for w in ("build", "setup", "solve")]
        k_mem = fit_exponent(Ts, [d["peak_rss_mb"] - d["rss_after_import_mb"] for _, d in fast])
        shown = ", ".join(f"{w} {k:.2f}" for w, k in zip(("build", "setup", "solve", "memory"), ks + [k_mem])
                          if k is not None)
        linear = all(k is not None and k <= 1.2 for k in ks + [k_mem])
        rows.append(["long horizon auto, T=50..800: time and memory linear in T (fitted k <= 1.2)", shown,
                     "yes" if linear else "NO"])
        iters = [(T, phase(d, "solve") / d["iterations"]) for T, d in fast if (d.get("iterations") or 0) > 0]
        if len(iters) == len(fast):  # the solver's own work: longer plans also take more iterations
            k_iter = fit_exponent([T for T, _ in iters], [t for _, t in iters])
            counts = "/".join(str(d["iterations"]) for _, d in fast)
            rows.append(["(route) long horizon auto, T=50..800: solve time per iteration, fitted k",
                         f"{k_iter:.2f} (iterations {counts})", "—"])
    comp = load("ours", "lh_ipopt-compiled_T200")
    if comp is not None:
        if ok(comp):
            t = comp["setup_s"]  # wall time: gcc runs in a child process, outside this process's CPU clock
            good = t <= COMPILE_BUDGET_S and comp["did_solve"]
            rows.append([f"long horizon T=200 compile=True: compiles within {COMPILE_BUDGET_S:.0f} s (empty cache, "
                         "wall) and converges", f"{t:.1f} s, {'solved' if comp['did_solve'] else 'not solved'}",
                         "yes" if good else "NO"])
            if ok(pub):
                rows.append(["(route) long horizon T=200 compile=True (mapped step functions): solve vs the "
                             "published IPOPT", f"{phase(pub, 'solve') / phase(comp, 'solve'):.1f}x, cost "
                             f"{comp['cost']:.5g}", "—"])
            fc = load("ours", "lh_fatrop-compiled_T200")
            if ok(pub) and ok(fc):
                rel = abs(fc["cost"] - pub["cost"]) / max(abs(pub["cost"]), 1e-12)
                rows.append(["(route) long horizon T=200 fatrop in step order, compiled: solve vs the published "
                             "IPOPT (compile, wall, empty cache)", f"{phase(pub, 'solve') / phase(fc, 'solve'):.1f}x "
                             f"({fc['setup_s']:.1f} s)", "yes" if rel <= 0.01 and fc["did_solve"] else "NO"])
        else:
            rows.append([f"long horizon T=200 compile=True: compiles within {COMPILE_BUDGET_S:.0f} s and converges",
                         str(comp.get("reason", comp.get("status")))[:40], "NO"])
    return rows


def targets_rows() -> list[list[str]]:
    """Issue 16's targets against this run's JSONs (rows only for the cases that ran)."""
    rows = []

    def add(target, value, ok):  # ok None: a reference row, measured but no target
        rows.append([target, value, "ref" if ok is None else "yes" if ok else "NO"])

    tracik = load("tracik", "fig8_tracik")
    for manip in (0, 1):
        paired = load("ours", f"fig8_paired_manip{manip}")
        if paired and paired.get("status") == "ok":  # one process, interleaved: these ratios are the robust ones
            r, r_dm = paired["ratio_to_tracik"]["ours"], paired["ratio_to_tracik"]["ours_dm"]
            add(f"fig-8 manip{manip}, paired: whole cycle <= 1x TracIK's direct call (median)", f"{r:.2f}x", r <= 1.0)
            extra = 1e6 * paired["dm_extra_s"]
            if "dm_extra_per_block_s" in paired:  # the median of the per-round differences (drift cancels)
                per_block = 1e6 * paired["dm_extra_per_block_s"]
                add(f"fig-8 manip{manip}, paired: optas.DM inputs cost <= 10 us more than NumPy (median per round)",
                    f"{per_block:+.1f} us ({extra:+.1f} of all cycles)", per_block <= 10.0)
            else:
                add(f"fig-8 manip{manip}, paired: optas.DM inputs cost <= 10 us more than NumPy (median)",
                    f"{extra:+.1f} us", extra <= 10.0)
            add(f"(ref) fig-8 manip{manip}, paired: optas.DM inputs against TracIK (median)", f"{r_dm:.2f}x", None)
        # the same targets from separate processes, minutes apart: this host's speed drifts by up to 2x
        # within seconds (benchmarks/README.md), so these are printed for reference only
        numpy_in, dm_in = load("ours", f"fig8_fast_manip{manip}"), load("ours", f"fig8_fastdm_manip{manip}")
        if numpy_in and numpy_in.get("status") == "ok" and tracik and tracik.get("status") == "ok":
            r = stats_ms(numpy_in)["median"] / stats_ms(tracik)["median"]
            add(f"(ref) fig-8 manip{manip}, separate processes: whole cycle against TracIK (median)", f"{r:.2f}x",
                None)
        if numpy_in and dm_in and numpy_in.get("status") == dm_in.get("status") == "ok":
            extra = 1e3 * (stats_ms(dm_in)["median"] - stats_ms(numpy_in)["median"])
            add(f"(ref) fig-8 manip{manip}, separate processes: optas.DM inputs against NumPy (median)",
                f"{extra:+.1f} us", None)
    rows.extend(long_horizon_targets())
    ipopt_ours, pub = load("ours", "arm_mpc_ipopt"), load("published", "arm_mpc_ipopt")
    # the 1 kHz target is the controller the issue proposes: one real-time SQP step per cycle from the
    # shifted plan; the same problem solved to convergence each cycle is printed beside it, as reference
    for name, key, is_target in (("auto, real-time iterations", "arm_mpc_auto-rti", True),
                                 ("auto to convergence (reference)", "arm_mpc_fast", False)):
        fast = load("ours", key)
        if not fast or fast.get("status") != "ok":
            continue

        def check(target, value, ok, is_target=is_target):
            add(target, value, ok if is_target else None)

        t = stats_ms(fast)
        check(f"arm MPC {name}: median <= 1 ms", f"{t['median']:.2f} ms", t["median"] <= 1.0)
        check(f"arm MPC {name}: p99 <= 2 ms", f"{t['p99']:.2f} ms", t["p99"] <= 2.0)
        check(f"arm MPC {name}: every cycle solved", solved_cell(fast), all(fast["solved"]))
        check(f"arm MPC {name}: obstacle violated by <= 1 mm", f"{1e3 * min(fast['clearance_m']):.3f} mm",
              min(fast["clearance_m"]) >= -1e-3)
        if ipopt_ours and ipopt_ours.get("status") == "ok":
            e_fast = sum(fast["pos_err_m"]) / len(fast["pos_err_m"])
            e_ref = sum(ipopt_ours["pos_err_m"]) / len(ipopt_ours["pos_err_m"])
            check(f"arm MPC {name}: tracking within 10 % of IPOPT's", f"{1e3 * e_fast:.1f} / {1e3 * e_ref:.1f} mm",
                  e_fast <= 1.1 * e_ref)
        if pub and pub.get("status") == "ok":
            r = stats_ms(pub)["median"] / t["median"]
            check(f"arm MPC {name}: >= 50x the published IPOPT (median)", f"{r:.1f}x", r >= 50)
    paired = load("ours", "arm_mpc_paired")
    if paired and paired.get("status") == "ok":  # one process, interleaved with qrqp's step
        med, p99 = ({k: 1e3 * v for k, v in paired[w].items()} for w in ("median_s", "p99_s"))
        add("arm MPC auto, real-time iterations, paired with qrqp's: median <= 1 ms",
            f"{med['hpipm']:.2f} ms (qrqp {med['qrqp']:.2f})", med["hpipm"] <= 1.0)
        add("arm MPC auto, real-time iterations, paired with qrqp's: p99 <= 2 ms",
            f"{p99['hpipm']:.2f} ms (qrqp {p99['qrqp']:.2f})", p99["hpipm"] <= 2.0)
        add("arm MPC auto, real-time iterations, paired: every cycle solved", solved_cell(paired),
            all(paired["solved"]))
    return rows


def report(jobs) -> str:
    keys_by_group = {}
    for j in jobs:
        keys_by_group.setdefault(j["group"], [])
        if j["key"] not in keys_by_group[j["group"]]:
            keys_by_group[j["group"]].append(j["key"])
    sections = []

    fig8 = keys_by_group.get("fig8", []) + keys_by_group.get("tracik", [])
    if fig8:
        rows = []
        for key in fig8:
            if key == "fig8_tracik":
                d = load("tracik", key)
                rows.append(["TracIK (6-D pose)", "-", "-", "-", cell(d, "median"), cell(d, "mean"), cell(d, "p95"),
                             "-", "-", "-", solved_cell(d), err_cell(d)])
                continue
            dp, do = load("published", key), load("ours", key)
            rows.append([key.replace("fig8_", ""),
                         cell(dp, "median"), cell(dp, "mean"), cell(dp, "p95"),
                         cell(do, "median"), cell(do, "mean"), cell(do, "p95"),
                         ratio(dp, do, "median"), ratio(dp, do, "mean"), ratio(dp, do, "p95"),
                         f"{solved_cell(dp)} / {solved_cell(do)}",
                         f"{err_cell(dp)} / {err_cell(do)}"])
        header = ["fig-8 IK [ms/cycle]", "pub med", "pub mean", "pub p95", "ours med", "ours mean", "ours p95",
                  "ratio med", "ratio mean", "ratio p95", "solved pub/ours", "max err mm pub/ours"]
        sections.append(("fig-8 IK: per-cycle time (reset_initial_seed + reset_parameters + solve + the solution "
                         "read out as NumPy), ms;"
                         " ratio = published / ours (>1: ours faster); TracIK row in the 'ours' columns",
                         rows, header))
        # The targets for the fastest configuration, side by side: ours / TracIK and
        # published SLSQP (same cost) / ours.
        tracik = load("tracik", "fig8_tracik") if "fig8_tracik" in fig8 else None
        rows = []
        for manip in (0, 1):
            fast, slsqp = load("ours", f"fig8_fast_manip{manip}"), load("published", f"fig8_slsqp_manip{manip}")
            if not fast or fast.get("status") != "ok":
                continue
            rows.append([f"fast_manip{manip}", cell(fast, "median"), cell(fast, "mean"), solved_cell(fast),
                         ratio(fast, tracik, "median"), ratio(fast, tracik, "mean"),
                         ratio(slsqp, fast, "median"), ratio(slsqp, fast, "mean")])
        if rows:
            header = ["fastest", "ours med", "ours mean", "solved", "/ TracIK med", "/ TracIK mean",
                      "pub SLSQP / ours med", "pub SLSQP / ours mean"]
            sections.append(("fig-8 IK, the fastest configuration against TracIK (< 1: faster than TracIK) and "
                             "against the published SLSQP with the same cost (> 1: ours faster)", rows, header))

    lh = keys_by_group.get("long_horizon", [])
    if lh:
        rows = []
        fits = {}
        for key in lh:
            solver, T = key.split("_")[1], int(key.split("_T")[1])
            for impl in ("published", "ours"):
                d = load(impl, key)
                if d is None:
                    continue
                if d.get("status") != "ok":
                    rows.append([f"{solver} T={T}", impl, d.get("status"), "", "", "", "", "", ""])
                    continue
                rows.append([f"{solver} T={T}", impl, f"{phase(d, 'build'):.3f}", f"{phase(d, 'setup'):.3f}",
                             f"{phase(d, 'solve'):.3f}", str(d.get("iterations")), "yes" if d["did_solve"] else "NO",
                             f"{d['peak_rss_mb']:.0f}", f"{d['peak_rss_mb'] - d['rss_after_import_mb']:.0f}"])
                fits.setdefault((solver, impl), []).append((T, phase(d, "build"), phase(d, "setup"), phase(d, "solve")))
        header = ["long horizon", "impl", "build s", "setup s", "solve s", "iters", "solved",
                  "peak RSS MiB", "RSS-import MiB"]
        sections.append(("long horizon: build / setup / solve [s], peak memory = ru_maxrss of the case process",
                         rows, header))
        frows = []
        for (solver, impl), pts in sorted(fits.items()):
            Ts = [p[0] for p in pts]
            e = [fit_exponent(Ts, [p[i] for p in pts]) for i in (1, 2, 3)]
            frows.append([f"{solver}", impl] + ["-" if x is None else f"{x:.2f}" for x in e]
                         + ["linear" if e[0] is not None and e[0] < 1.2 else "SUPERLINEAR" if e[0] else "-"])
        sections.append(("long horizon: fitted exponent k in time ~ T^k (1 = linear)", frows,
                         ["solver", "impl", "k build", "k setup", "k solve", "build growth"]))

    mpc = keys_by_group.get("mpc", [])
    if mpc:
        rows = []
        for key in mpc:
            dp, do = load("published", key), load("ours", key)
            rows.append([key.replace("mpc_", ""),
                         cell(dp, "median"), cell(dp, "mean"), cell(dp, "p95"),
                         cell(do, "median"), cell(do, "mean"), cell(do, "p95"),
                         ratio(dp, do, "median"), ratio(dp, do, "mean"), ratio(dp, do, "p95"),
                         f"{solved_cell(dp)} / {solved_cell(do)}"])
        header = ["MPC [ms/cycle]", "pub med", "pub mean", "pub p95", "ours med", "ours mean", "ours p95",
                  "ratio med", "ratio mean", "ratio p95", "solved pub/ours"]
        sections.append(("point-mass MPC (T=20): per-cycle time, ms; ratio = published / ours", rows, header))

    arm = keys_by_group.get("arm_mpc", [])
    if arm:
        rows = []
        for key in arm:
            for impl in ("published", "ours"):
                d = load(impl, key)
                if d is None:
                    continue
                if d.get("status") != "ok":
                    rows.append([key.replace("arm_mpc_", ""), impl, d.get("status"), "", "", "", "", "", ""])
                    continue
                rows.append([key.replace("arm_mpc_", ""), impl, cell(d, "median"), cell(d, "p99"), solved_cell(d),
                             f"{1e3 * sum(d['pos_err_m']) / len(d['pos_err_m']):.1f}",
                             f"{1e3 * min(d['clearance_m']):.3f}", f"{d['setup_s']:.1f}",
                             (d.get("solver_desc") or "")[:60]])
        sections.append(("arm MPC (KUKA LWR, T=20, sphere obstacle): per-cycle time, ms; tracking error = mean "
                         "end-effector distance to the target; clearance < 0: inside the sphere",
                         rows, ["arm MPC", "impl", "med ms", "p99 ms", "solved", "mean err mm", "min clear mm",
                                "setup s", "configuration"]))
    if keys_by_group.get("collision"):  # issue 29: optas beside Drake in one process, judged by coal
        rows = []
        ik = load("ours", "collision_ik")
        if ik and ik.get("status") == "ok":
            for impl, r in ik["summary"].items():
                rows.append([f"IK: {impl}", f"{r['solved']}/{r['n']}", f"{r['median_ms']:.3f}", f"{r['p90_ms']:.2f}",
                             f"{r['ratio_to_drake_snopt']:.3f}", f"{r['setup_s']:.2f}"])
        plan = load("ours", "collision_plan")
        if plan and plan.get("status") == "ok":
            rows.append(["plan T=40: optas auto", f"{plan['passed']}/{plan['n']}", f"{plan['median_ms']:.0f}", "",
                         "", f"{plan['build_setup_s']:.2f}"])
        cloud = load("ours", "collision_cloud")
        if cloud and cloud.get("status") == "ok":
            c = cloud["summary"]
            rows.append([f"IK among {c['points']} points: optas auto", f"{c['solved']}/{c['targets']}",
                         f"{c['median_ms']:.3f}", f"{c['p90_ms']:.2f}", "", f"{c['setup_s']:.2f}"])
        if rows:
            sections.append(("collision (LWR among a table, a post and two spheres; margin 1 cm; passed = coal's "
                             "exact check): ms per solve, ratio = / Drake + SNOPT's median (< 1: faster)", rows,
                             ["case", "passed", "median ms", "p90 ms", "ratio", "setup s"]))
    targets = targets_rows()
    if targets:  # every issue-16 target this run measured, yes or NO (and the reference rows, "ref")
        sections.append(("issue 16 targets, measured in this run; 'ref': measured for reference, no target (fig-8 "
                         "from separate processes: the paired case times ours and TracIK interleaved in one "
                         "process; the arm MPC solved to convergence every cycle: SQP needs up to 32 iterations "
                         "when the obstacle becomes active, and the 1 kHz target is the real-time controller)",
                         targets, ["target", "measured", "holds"]))

    loads = []
    for j in jobs:
        d = load(j["impl"], j["key"])
        if d and (d.get("env") or {}).get("loadavg"):
            loads.append(d["env"]["loadavg"][0])
    clock = ("CPU time of the case process (time.process_time)" if CLOCK == "cpu"
             else "wall-clock time (time.perf_counter)")
    head = f"clock: {clock}"
    if loads:
        head += f"; 1-min load average seen by the cases: {min(loads):.2f} .. {max(loads):.2f} (2 cores)"
    text, md = [head], [head]
    for title, rows, header in sections:
        text += ["", title, table(rows, header)]
        md += ["", f"**{title}**", "", md_table(rows, header)]
    # n/a reasons, once each
    reasons = set()
    for j in jobs:
        d = load(j["impl"], j["key"])
        if d and d.get("status") in ("n/a", "error"):
            reasons.add(f"{j['impl']} {j['key']}: {d.get('status')}: {d.get('reason', '')[:300]}")
    if reasons:
        text += ["", "not run / failed:"] + [f"  {r}" for r in sorted(reasons)]
        md += ["", "Not run / failed:", ""] + [f"- {r}" for r in sorted(reasons)]
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "summary.md").write_text("\n".join(md).strip() + "\n")
    return "\n".join(text)


# --------------------------------------------------------------------------
# Plots
# --------------------------------------------------------------------------

COLORS = {"published": "tab:blue", "ours": "tab:green", "tracik": "tab:red"}


def plots(jobs) -> list[Path]:
    os.environ.setdefault("MPLBACKEND", "Agg")
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        import numpy as np
    except ImportError:
        print("(matplotlib not installed: no plots)")
        return []
    saved = []
    keys = sorted({(j["group"], j["key"], j["impl"]) for j in jobs})
    ok = {(k, i): load(i, k) for g, k, i in keys}
    ok = {ki: d for ki, d in ok.items() if d and d.get("status") == "ok"}

    # fig-8: box plots of per-cycle time, one panel per manipulability setting
    fig8 = [(k, i) for (k, i) in ok if k.startswith("fig8_") and k != "fig8_tracik"]
    if fig8 or ("fig8_tracik", "tracik") in ok:
        fig, axes = plt.subplots(1, 2, figsize=(13, 5), sharey=True)
        for ax, manip in zip(axes, (0, 1)):
            data, labels, colors = [], [], []
            for s in FIG8_SOLVERS:
                for impl in ("published", "ours"):
                    d = ok.get((f"fig8_{s}_manip{manip}", impl))
                    if d:
                        data.append(np.asarray(cyc(d)) * 1e3)
                        labels.append(f"{s}\n{impl}")
                        colors.append(COLORS[impl])
            d = ok.get(("fig8_tracik", "tracik"))
            if d:  # the reference in both panels: the targets compare both settings with it
                data.append(np.asarray(cyc(d)) * 1e3)
                labels.append("TracIK")
                colors.append(COLORS["tracik"])
            if data:
                bp = ax.boxplot(data, showfliers=False, patch_artist=True)
                for patch, c in zip(bp["boxes"], colors):
                    patch.set_facecolor(c)
                    patch.set_alpha(0.5)
                ax.set_xticks(range(1, len(labels) + 1), labels, fontsize=8)
            ax.set_yscale("log")
            ax.set_title(f"fig-8 IK, {'with' if manip else 'no'} manipulability term")
            ax.grid(True, which="both", axis="y", alpha=0.3)
        axes[0].set_ylabel("per-cycle time [ms] (whiskers 1.5 IQR, no outliers)")
        fig.tight_layout()
        saved.append(RESULTS / "fig8_cycle_time_box.png")
        fig.savefig(saved[-1], dpi=110)
        plt.close(fig)

        fig, axes = plt.subplots(2, 2, figsize=(13, 8), sharex=True)
        for col, manip in enumerate((0, 1)):
            for (k, impl), d in sorted(ok.items()):
                if not (k.endswith(f"manip{manip}") or k == "fig8_tracik"):
                    continue
                if not k.startswith("fig8_"):
                    continue
                lab = f"{k.replace('fig8_', '').replace(f'_manip{manip}', '')} {impl}"
                ls = "-" if impl == "ours" else "--" if impl == "published" else ":"
                axes[0, col].plot(np.asarray(cyc(d)) * 1e3, ls, lw=0.6, label=lab)
                axes[1, col].plot(np.asarray(d["pos_err_m"]) * 1e3, ls, lw=0.6, label=lab)
            axes[0, col].set_yscale("log")
            axes[0, col].set_title(f"fig-8 IK, manipulability {'on' if manip else 'off'}")
            axes[0, col].set_ylabel("cycle time [ms]")
            axes[1, col].set_ylabel("position error [mm]")
            axes[1, col].set_yscale("log")
            axes[1, col].set_xlabel("cycle")
            if axes[0, col].get_legend_handles_labels()[0]:
                axes[0, col].legend(fontsize=7, ncol=2)
        fig.tight_layout()
        saved.append(RESULTS / "fig8_cycle_time_series.png")
        fig.savefig(saved[-1], dpi=110)
        plt.close(fig)

    lh = [(k, i) for (k, i) in ok if k.startswith("lh_")]
    if lh:
        fig, axes = plt.subplots(1, 3, figsize=(14, 4.5))
        series = {}
        for (k, impl), d in ok.items():
            if not k.startswith("lh_"):
                continue
            solver, T = k.split("_")[1], int(k.split("_T")[1])
            series.setdefault((solver, impl), []).append((T, phase(d, "build"), phase(d, "setup"), phase(d, "solve")))
        for (solver, impl), pts in sorted(series.items()):
            pts.sort()
            Ts = [p[0] for p in pts]
            for ax, idx, what in zip(axes, (1, 2, 3), ("build", "setup", "solve")):
                ax.loglog(Ts, [p[idx] for p in pts], "o-" if impl == "ours" else "s--",
                          color=COLORS[impl], alpha=1.0 if solver == "ipopt" else 0.6,
                          label=f"{impl} {solver}")
                ax.set_title(f"long horizon: {what} time")
                ax.set_xlabel("T (steps)")
                ax.set_ylabel("seconds")
                ax.grid(True, which="both", alpha=0.3)
        if series:
            Tmin = min(p[0] for v in series.values() for p in v)
            Tmax = max(p[0] for v in series.values() for p in v)
            b0 = min(p[1] for v in series.values() for p in v if p[0] == Tmin)
            axes[0].loglog([Tmin, Tmax], [b0, b0 * Tmax / Tmin], "k:", lw=0.8, label="linear")
        axes[0].legend(fontsize=8)
        fig.tight_layout()
        saved.append(RESULTS / "long_horizon.png")
        fig.savefig(saved[-1], dpi=110)
        plt.close(fig)

    mpc = [(k, i) for (k, i) in ok if k.startswith("mpc_")]
    if mpc:
        fig, axes = plt.subplots(1, 2, figsize=(13, 4.5))
        data, labels, colors = [], [], []
        for (k, impl), d in sorted(ok.items()):
            if not k.startswith("mpc_"):
                continue
            c = np.asarray(cyc(d)) * 1e3
            axes[0].plot(c, "-" if impl == "ours" else "--", lw=0.7, label=f"{k[4:]} {impl}")
            data.append(c)
            labels.append(f"{k[4:]}\n{impl}")
            colors.append(COLORS[impl])
        axes[0].set_yscale("log")
        axes[0].set_xlabel("cycle")
        axes[0].set_ylabel("cycle time [ms]")
        axes[0].legend(fontsize=8)
        axes[0].set_title("point-mass MPC, per-cycle time")
        bp = axes[1].boxplot(data, showfliers=False, patch_artist=True)
        for patch, c in zip(bp["boxes"], colors):
            patch.set_facecolor(c)
            patch.set_alpha(0.5)
        axes[1].set_xticks(range(1, len(labels) + 1), labels, fontsize=8)
        axes[1].set_yscale("log")
        axes[1].set_title("per-cycle time distribution [ms]")
        fig.tight_layout()
        saved.append(RESULTS / "mpc_cycle_time.png")
        fig.savefig(saved[-1], dpi=110)
        plt.close(fig)
    return saved


# --------------------------------------------------------------------------


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="few cycles and small T, for smoke-testing")
    ap.add_argument("--only", help=f"comma-separated case groups: {','.join(GROUPS)}")
    ap.add_argument("--no-published", action="store_true", help="do not run the published package")
    ap.add_argument("--report-only", action="store_true", help="only re-print tables and plots from saved JSONs")
    ap.add_argument("--cycles", type=int, help="fig-8 cycles (default 2000, quick 50)")
    ap.add_argument("--mpc-cycles", type=int, help="MPC cycles (default 300, quick 30)")
    ap.add_argument("--arm-cycles", type=int, help="arm-MPC cycles (default 200, quick 20)")
    ap.add_argument("--T", help="long-horizon T values, comma-separated (default 50,100,200,400; quick 10,20)")
    ap.add_argument("--clock", choices=["cpu", "wall"], default="cpu",
                    help="which per-cycle clock the tables and plots use (both are recorded; default cpu)")
    ap.add_argument("--core", type=int, default=0, help="CPU core for taskset (default 0)")
    ap.add_argument("--timeout", type=float, default=3600.0, help="seconds per case process")
    args = ap.parse_args(argv)
    global CLOCK, RESULTS
    CLOCK = args.clock
    if args.quick:  # smoke tests never overwrite the full run's results
        RESULTS = RESULTS / "quick"

    jobs = plan(args)
    if not args.report_only:
        pythons = {"ours": ours_python()}
        # Imports from bytecode for both packages: pip compiled the published one at install time,
        # while the editable source tree is compiled on import unless cached (never, under
        # PYTHONDONTWRITEBYTECODE), which would put ~50 ms of compiling into our build and setup.
        subprocess.run([pythons["ours"], "-m", "compileall", "-q", str(ROOT / "src" / "optas")], check=False)
        ensure_tracik(pythons["ours"])
        pythons["tracik"] = pythons["ours"]
        if not args.no_published:
            pub = ensure_published_venv()
            if pub is None:
                jobs = [j for j in jobs if j["impl"] != "published"]
            else:
                pythons["published"] = pub
        print(f"ours:      {pythons['ours']}")
        if "published" in pythons:
            print(f"published: {pythons['published']}")
        print(f"{len(jobs)} case runs, pinned with taskset -c {args.core}; raw JSON in "
              f"{(RESULTS / 'raw').relative_to(ROOT)}/", flush=True)
        run_jobs(jobs, pythons, args)
    global ALLOWED
    ALLOWED = {(j["impl"], j["key"]) for j in jobs}
    print(report(jobs))
    for p in plots(jobs):
        print(f"plot: {p.relative_to(ROOT)}")
    print(f"summary: {(RESULTS / 'summary.md').relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
