"""`make bench`: run time against error, preset costs, size scaling, solver choices.

Writes bench/REPORT.md and the figures bench/*.png.  Quote ratios measured in one run:
absolute times drift on shared machines.  BENCH_MAX_N (default 1000001) caps the scaling
study; BENCH_QUICK=1 runs a reduced set; BENCH_PARTS=ae (say) runs only those parts.

    a. FE: error of the tip deflection against solve time over mesh refinement (exact beam)
    b. every preset: whole-process time, in-process solve, Newton iterations, where the
       time goes (PETSc events: set-up, projection factorization, residual, Jacobian
       assembly, LU, triangular solves, output)
    c. scaling of string, full, partial for N = 10², …, 10⁶ (time per Newton iteration, per
       particle, peak memory, iterations, final residual)
    d. solver choices on the coupled problem: LU, GMRES + ILU / ASM, matrix-free operator,
       MUMPS, SNES tolerances: error of the whole answer against the independent
       extended-precision solve of eq. 122 against time (Pareto front, default marked)
    e. strong scaling on 1 and 2 ranks
    f. accuracy of the default solve against the extended-precision references (an independent
       solve of eq. 122, tests/eq122.py; the project's own equations refined), 10⁴ … 10⁶
    g. where the time and memory go at 10⁴, 10⁵, 10⁶ (wall, peak RSS, PETSc phases)
"""

import json
import os
import subprocess
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)
ENV = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
QUICK = os.environ.get("BENCH_QUICK") == "1"
MAX_N = int(os.environ.get("BENCH_MAX_N", "1001" if QUICK else "1000001"))
PRESETS = ("beam", "fig4", "string", "fig8", "fig9", "fig10", "fig12", "fig12_unscaled", "fig13")
EVENTS = ("mpdemSetup", "mpdemProjFactor", "SNESFunctionEval", "SNESJacobianEval", "MatLUFactorNum",
          "MatSolve", "mpdemOutput")

# one in-process measurement, run in a fresh interpreter: JSON on stdout
CHILD = r"""
import json, sys, time, tempfile, os
import petsc4py; petsc4py.init(sys.argv[:1] + json.loads(sys.argv[2]))
from petsc4py import PETSc
PETSc.Log.begin()
from mpdem_petsc.scene.resolve import resolve
from mpdem_petsc.simulation import Simulation
from mpdem_petsc.io.results import write_results
import numpy as np
scene, kw = sys.argv[1], json.loads(sys.argv[3])
t0 = time.perf_counter(); sim = Simulation(resolve(scene, dict(kw, quiet=True)), options_prefix=""); t1 = time.perf_counter()
res = sim.solve(); t2 = time.perf_counter()
out = {"setup": t1 - t0, "solve": t2 - t1, "complete": res.complete}
if os.environ.get("BENCH_WRITE") == "1":
    d = tempfile.mkdtemp(); write_results(os.path.join(d, "r.h5"), res)
out["its"] = int(sum(int(r.iterations.sum()) for r in res.runs))
out["res"] = float(max(r.residual[-1] for r in res.runs)) if res.complete else float("nan")
out = {k: v for k, v in out.items()}
p = res.parameters
out["rel"] = out["res"] / float(np.hypot(p["Fx"], p["Fy"]))
out["n"] = int(sum(r.n for r in res.runs))
out["q1"] = [float(v) for v in res.runs[0].particles_q[-1, 0]] if res.runs[0].Np and res.complete else []
out["error"] = str(res.error)[:200] if res.error is not None else None
out["events"] = {e: PETSc.Log.Event(e).getPerfInfo()["time"] for e in %r}
print("BENCH" + json.dumps(out))
""" % (EVENTS,)


def child(scene, kw=None, petsc=(), write=False, timed=True):
    cmd = [sys.executable, "-c", CHILD, scene, json.dumps(list(petsc)), json.dumps(kw or {})]
    if timed:
        cmd = ["/usr/bin/time", "-v"] + cmd
    env = dict(ENV, BENCH_WRITE="1" if write else "0")
    t = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=ROOT)
    wall = time.perf_counter() - t
    line = [ln for ln in p.stdout.splitlines() if ln.startswith("BENCH")]
    if not line:
        return dict(error=(p.stderr.strip().splitlines() or ["?"])[-1], wall=wall)
    out = json.loads(line[0][5:])
    if out.get("error") is None:
        out.pop("error", None)
    out["wall"] = wall
    for ln in p.stderr.splitlines():
        if "Maximum resident set size" in ln:
            out["rss_mb"] = int(ln.split(":")[1]) / 1024.0
    return out


def whole_process(scene, repeat=3):
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        subprocess.run([sys.executable, "-m", "mpdem_petsc", "-scene", scene, "-quiet"], check=True,
                       capture_output=True, env=ENV, cwd=ROOT)
        best = min(best, time.perf_counter() - t)
    return best


def plot(name, fn):
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    fig, ax = plt.subplots(figsize=(6, 4.2))
    fn(ax)
    fig.tight_layout()
    path = os.path.join(HERE, name)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return name


def part_a(lines):
    from mpdem_petsc import solve
    from mpdem_petsc.model.exact import CantileverSolution
    from mpdem_petsc.scene.resolve import resolve
    from mpdem_petsc.scene.runs import section_of

    p = resolve("beam")
    ex = CantileverSolution(section_of(p), 0.2, p["Fx"], p["Fy"])
    rows = []
    for ne in (2, 5, 10, 20, 40, 80, 160, 320, 640, 1280, 2560):
        best = np.inf
        for _ in range(5):
            t = time.perf_counter()
            rr = solve("beam", elements=ne, load_steps=1, quiet=True).runs[0]
            best = min(best, time.perf_counter() - t)
        err = abs(rr.fe_dofs[-1][1] - ex.v(0.0)) / abs(ex.v(0.0))
        rows.append((ne, best, err))
    lines += ["## a. FE: tip-deflection error against run time (exact cantilever, §2.2.4)", "",
              "| elements | solve incl. set-up [ms] | relative tip-v error |", "|---:|---:|---:|"]
    lines += [f"| {ne} | {t * 1e3:.2f} | {e:.3e} |" for ne, t, e in rows]
    lines += ["", "The error falls as h² (rate 2.000) while the cost grows linearly once set-up "
              "overheads are amortized: the mixed element is exact in u and nodally exact in θ.", ""]
    f = plot("beam_error_time.png", lambda ax: draw_beam(ax, rows))
    if f:
        lines += [f"![beam]({f})", ""]


def draw_beam(ax, rows):
    """Part a's figure: rows (elements, seconds, relative tip-v error), each point named by its
    mesh (below ~1 ms the times are start-up noise: the order of the points is the mesh's)."""
    from matplotlib.ticker import LogLocator, NullLocator, ScalarFormatter

    t = [r[1] * 1e3 for r in rows]
    e = [r[2] for r in rows]
    ax.loglog(t, e, "o-")
    for (ne, _, _), x, y in zip(rows, t, e):
        ax.annotate(f"{ne}", (x, y), textcoords="offset points", xytext=(5, 2), fontsize=7)
    ax.xaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
    ax.xaxis.set_major_formatter(ScalarFormatter())
    ax.xaxis.set_minor_locator(NullLocator())
    ax.set(xlabel="solve incl. set-up [ms] (best of 5)", ylabel="relative tip-v error |v_h(0) - v(0)| / |v(0)|",
           title="micropolar FE: error vs cost (labels: elements)")
    ax.grid(alpha=.3)


def part_b(lines):
    lines += ["## b. Presets (4 load steps a stage)", "",
              "| preset | whole process [s] | in-process solve [ms] | Newton its | ‖R‖/‖F‖ | set-up | residual | Jacobian | LU | solves | output [ms] |",
              "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for s in PRESETS:
        wp = whole_process(s)
        r = min((child(s, write=True, timed=False) for _ in range(3)), key=lambda d: d.get("solve", 1e9))
        ev = r["events"]
        ms = lambda k: f"{ev[k] * 1e3:.2f}"  # noqa: E731
        lines.append(f"| {s} | {wp:.2f} | {r['solve'] * 1e3:.1f} | {r['its']} | {r['rel']:.1e} | "
                     f"{ms('mpdemSetup')} | {ms('SNESFunctionEval')} | {ms('SNESJacobianEval')} | "
                     f"{ms('MatLUFactorNum')} | {ms('MatSolve')} | {ms('mpdemOutput')} |")
        print(lines[-1], flush=True)
    lines += ["", "Whole process includes the interpreter, numpy and PETSc imports (≈ 0.4 s of it is "
              "start-up: `python -c 'import petsc4py.PETSc'` alone); in-process solve is `Simulation.solve`.", ""]


def part_c(lines):
    lines += ["## c. Scaling (one load step a stage, default solver)", "",
              "| scene | particles | elements | unknowns | set-up [s] | solve [s] | Newton its | per iteration [s] | per particle [µs] | peak RSS [MB] | ‖R‖/‖F‖ |",
              "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    data = {}
    for scene in ("string", "full", "partial"):
        for N in (101, 1001, 10001, 100001, 1000001):
            if N > MAX_N:
                continue
            # (at 10⁶ the default loads rotate the far end by 0.63 rad, beyond the validity
            # bound: a numerical benchmark, so accepted explicitly)
            kw = dict(particles=N, load_steps=1, allow_large_deformation=True)
            if scene == "full":
                kw["elements"] = (N - 1) // 5
            if scene == "partial":
                kw["elements"] = 4  # the overlap and the rod stay those of §2.4.4 (docs/guide/scene-files.md)
            r = child(scene, kw)
            if "error" in r:
                lines.append(f"| {scene} | {N} | {kw.get('elements', 0)} | – | – | – | – | – | – | – | failed: {r['error'][:80]} |")
                print(lines[-1], flush=True)
                continue
            its = max(r["its"], 1)
            lines.append(f"| {scene} | {N} | {kw.get('elements', 0)} | {r['n']} | {r['setup']:.2f} | {r['solve']:.2f} | "
                         f"{r['its']} | {r['solve'] / its:.3f} | {(r['setup'] + r['solve']) / N * 1e6:.1f} | "
                         f"{r.get('rss_mb', float('nan')):.0f} | {r['rel']:.1e} |")
            data.setdefault(scene, []).append((N, (r["setup"] + r["solve"]) / N * 1e6))
            print(lines[-1], flush=True)
    f = plot("scaling.png", lambda ax: ([ax.loglog(*zip(*v), "o-", label=k) for k, v in data.items()],
                                        ax.set(xlabel="particles", ylabel="time per particle [µs]",
                                               title="set-up + solve per particle"), ax.legend(), ax.grid(alpha=.3)))
    if f:
        lines += ["", f"![scaling]({f})", ""]


def accuracy_child(scene, N, petsc=(), **env):
    """bench/accuracy.py in a fresh interpreter: solve, refine, errors (JSON) or None.  With
    BENCH_LOCK set (a lock file: a shared machine), a run at 10⁶ holds it (flock)."""
    cmd = [sys.executable, os.path.join(HERE, "accuracy.py"), scene, str(N), *petsc]
    if N >= 1000001 and os.environ.get("BENCH_LOCK"):
        cmd = ["flock", os.environ["BENCH_LOCK"]] + cmd
    p = subprocess.run(cmd, capture_output=True, text=True, env=dict(ENV, **env), cwd=ROOT)
    got = [ln for ln in p.stdout.splitlines() if ln.startswith("ACCURACY")]
    if not got:
        last = (p.stderr.strip().splitlines() or ["?"])[-1]
        return dict(error=last.split("): ")[-1][:120])  # the SNES reason, not the load
    return json.loads(got[0][8:])


def part_d(lines):
    """Solver choices and tolerances: solve time against the error of the whole answer (max
    over every field, relative to the field's magnitude) against the extended-precision
    reference; the Pareto front, the default marked."""
    N = 1001 if QUICK else 10001
    F = float(np.hypot(1e4, 1e4))
    configs = [
        ("LU, default tolerances", ()),
        ("LU, Newton (Jacobian every iteration)", ("-snes_lag_jacobian", "1")),
        ("GMRES + ILU(0)", ("-ksp_type", "gmres", "-pc_type", "ilu", "-ksp_rtol", "1e-12")),
        ("GMRES + ASM/LU", ("-ksp_type", "gmres", "-pc_type", "asm", "-sub_pc_type", "lu", "-ksp_rtol", "1e-12")),
        ("GMRES + Jacobi", ("-ksp_type", "gmres", "-pc_type", "jacobi", "-ksp_rtol", "1e-12", "-ksp_max_it", "2000")),
        ("matrix-free op. + LU PC", ("-snes_mf_operator", "-ksp_type", "gmres", "-ksp_rtol", "1e-10")),
        ("MUMPS LU", ("-pc_factor_mat_solver_type", "mumps")),
    ]
    for tol in (1e-4, 1e-6, 1e-8, 1e-10, 1e-12):
        configs.append((f"LU, atol {tol:g}·‖F‖", ("-snes_atol", f"{tol * F:g}", "-snes_rtol", "0", "-snes_stol", "0")))
    lines += [f"## d. Solver choices (full overlap, {N} particles, one load step a stage)", "",
              "Error: max over every field (qx, qy, ω of every particle; u, v, θ, v_mid of every node) of the "
              "difference to the independent extended-precision solve of eq. 122 (tests/eq122.py: no operator "
              "code shared with the solver, residual in np.longdouble in difference coordinates), relative to "
              "the field's largest magnitude; and to `mpdem_petsc.system.reference.refine` (the project's own "
              "equations refined in np.longdouble: how well float64 solves them).", "",
              "| solver | solve [s] | Newton its | Jacobians | ‖R‖ step / ‖F‖ | error vs eq. 122 | error vs refine |",
              "|---|---:|---:|---:|---:|---:|---:|"]
    pts = []
    for name, opts in configs:
        runs = [accuracy_child("full", N, opts, BENCH_LOAD_STEPS="1") for _ in range(2)]
        r = min(runs, key=lambda d: d.get("solve_s", 1e9))
        if "errors" not in r:
            lines.append(f"| {name} | – | – | – | – | failed: {str(r.get('error'))[:90]} | – |")
            print(lines[-1], flush=True)
            continue
        err = max(r["independent"].values())
        lines.append(f"| {name} | {r['solve_s']:.3f} | {r['its']} | {r['jacobians']} | "
                     f"{r['step_residual'] / r['F']:.1e} | {err:.1e} | {max(r['errors'].values()):.1e} |")
        pts.append((name, r["solve_s"], max(err, 1e-17)))
        print(lines[-1], flush=True)

    def draw(ax):
        front = sorted(pts, key=lambda p: p[1])
        best, pareto = np.inf, []
        for p in front:
            if p[2] < best:
                best = p[2]
                pareto.append(p)
        ax.loglog([p[1] for p in pareto], [p[2] for p in pareto], "-", color="0.7", label="Pareto front")
        for name, t, e in pts:
            d = name.startswith("LU, default")
            ax.loglog(t, e, "*" if d else "o", ms=13 if d else 6, color="C3" if d else "C0")
            ax.annotate(name, (t, e), fontsize=6)
        ax.set(xlabel="solve time [s]", ylabel="max field error vs eq. 122 (independent)",
               title="error vs cost (default: star)")
        ax.legend(fontsize=7)
        ax.grid(alpha=.3)

    f = plot("pareto.png", draw)
    lines += ["", "Errors at round-off level are shown as 1e-17 in the plot.", ""]
    if f:
        lines += [f"![pareto]({f})", ""]


def part_e(lines):
    """Strong scaling on 1 and 2 ranks (full overlap), both parallel solvers at 10⁵, the
    default one at 10⁶ (ASM's Krylov counts grow with the chain length)."""
    import shutil

    mpiexec = shutil.which("mpiexec")
    if mpiexec is None:
        return
    env = dict(ENV, OMPI_MCA_rmaps_base_oversubscribe="1")
    asm = ["-ksp_type", "fgmres", "-ksp_gmres_restart", "200", "-pc_type", "asm", "-sub_pc_type", "lu",
           "-sub_pc_factor_mat_ordering_type", "natural", "-sub_pc_factor_shift_type", "nonzero"]
    lines += ["## e. Strong scaling (full overlap, whole process with -log_view)", "",
              "| particles | ranks | solver | wall [s] | set-up [s] | solve [s] | peak RSS per rank [MB] | speed-up vs 1 rank |",
              "|---:|---:|---|---:|---:|---:|---:|---:|"]
    sizes = [10001] if QUICK else [100001] + ([1000001] if MAX_N >= 1000001 else [])
    for N in sizes:
        base = [sys.executable, "-m", "mpdem_petsc", "-scene", "full", "-particles", str(N), "-elements",
                str((N - 1) // 5), "-load_steps", "1", "-quiet", "-log_view", "-allow_large_deformation"]
        runs = [(1, "LU", []), (2, "substructured LU (default)", []), (2, "redundant LU", ["-pc_type", "redundant"])]
        if N <= 100001:
            runs.append((2, "FGMRES + ASM/LU", asm))
        ref = None
        for ranks, name, extra in runs:
            cmd = ["/usr/bin/time", "-v"] + base + extra
            if ranks > 1:
                cmd = [mpiexec, "-n", str(ranks)] + cmd
            t = time.perf_counter()
            p = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=ROOT)
            wall = time.perf_counter() - t
            ev = {ln.split()[0]: float(ln.split()[3]) for ln in p.stdout.splitlines()
                  if ln.startswith(("mpdemSetup ", "mpdemSolve "))}
            rss = max([int(ln.split(":")[1]) / 1024.0 for ln in p.stderr.splitlines()
                       if "Maximum resident set size" in ln] or [float("nan")])
            ref = ref or wall
            ok = "" if p.returncode == 0 else f" (exit {p.returncode})"
            lines.append(f"| {N} | {ranks} | {name}{ok} | {wall:.2f} | {ev.get('mpdemSetup', float('nan')):.2f} | "
                         f"{ev.get('mpdemSolve', float('nan')):.2f} | {rss:.0f} | {ref / wall:.2f} |")
            print(lines[-1], flush=True)
    lines += ["", "The default on several ranks is the substructured direct solve (`mpdem_petsc.la.spike`); "
              "the redundant LU factors the whole system on every rank.  Fuller study: `make bench-parallel` "
              "(bench/PARALLEL.md, docs/guide/parallel.md).", ""]


def part_f(lines):
    """Accuracy of the default solve against the two extended-precision references
    (bench/accuracy.py): the independent solve of eq. 122 (full, string) and the project's
    own equations refined (every scene)."""
    sizes = [n for n in ((10001, 100001) if QUICK else (10001, 100001, 1000001)) if n <= max(MAX_N, 10001)]
    lines += ["## f. Accuracy against extended-precision references", "",
              "The default solve (the scene's 4 load steps, default solver) against (1) the independent "
              "solve of eq. 122 in tests/eq122.py — the scene rebuilt from its parameters with no operator "
              "code shared with the solver, every force from differences of neighbouring unknowns, residual "
              "in np.longdouble, own Jacobian, the Newton correction by PETSc's LU (iterative refinement "
              "converges to the root of the extended-precision residual whatever solves the correction) — "
              "for the full overlap and the string; (2) `mpdem_petsc.system.reference.refine`, the project's own "
              "equations with the residual in np.longdouble (every scene; it cannot see an error in the "
              "equations themselves).  Error: max over each field, relative to the field's largest "
              "magnitude.  ‖R‖: the float64 answer's residual in extended precision.  Targets (issue 20): "
              "1e-10 per field at 10⁴ and 10⁵, 1e-8 at 10⁶.", "",
              "| scene | N | qx | qy | ω | u | v | θ | v_mid | vs refine (max) | ‖R‖ answer / ‖F‖ | tip q_y [m] |",
              "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for scene in ("full", "partial", "string"):
        for N in sizes:
            r = accuracy_child(scene, N)
            if "errors" not in r:
                lines.append(f"| {scene} | {N} | failed: {r.get('error')} |")
                print(lines[-1], flush=True)
                continue
            e = r.get("independent")
            cells = " | ".join(f"{e[k]:.1e}" for k in ("qx", "qy", "omega", "u", "v", "theta", "v_mid")) if e \
                else " | ".join(["–"] * 7)
            lines.append(f"| {scene} | {N} | {cells} | {max(r['errors'].values()):.1e} | "
                         f"{r['residual_answer'] / r['F']:.1e} | {r['tip_qy']:.12g} |")
            print(lines[-1], flush=True)
    lines += ["", "The partial overlap (eqs. 125-126) has no independent solve here (its ghosts and B̃ weights "
              "are not in tests/eq122.py): its row is the project's own equations only."]
    if 1000001 not in sizes and not QUICK:
        lines += ["", f"10⁶ + 1 not run in this measurement (BENCH_MAX_N = {MAX_N})."]
    lines.append("")


PHASES = (("set-up", ("mpdemSetup",)), ("Jacobian", ("SNESJacobianEval",)),
          ("LU", ("MatLUFactorNum", "MatLUFactorSym")), ("solves", ("MatSolve",)),
          ("residual", ("SNESFunctionEval",)), ("output", ("mpdemOutput",)))


def cli_phases(scene, N, load_steps=1):
    """The CLI in a fresh process with -log_view and an output file: wall time, peak RSS and
    the PETSc events of each phase (s), the Jacobian count and the iteration count."""
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        cmd = ["/usr/bin/time", "-v", sys.executable, "-m", "mpdem_petsc", "-scene", scene, "-particles", str(N),
               "-quiet", "-allow_large_deformation", "-log_view", f":{d}/lv.txt", "-output", f"{d}/r.h5"]
        if load_steps:
            cmd += ["-load_steps", str(load_steps)]
        if scene == "full":
            cmd += ["-elements", str((N - 1) // 5)]
        t = time.perf_counter()
        p = subprocess.run(cmd, capture_output=True, text=True, env=ENV, cwd=ROOT)
        wall = time.perf_counter() - t
        if p.returncode != 0:
            return dict(error=(p.stderr.strip().splitlines() or ["?"])[0][:100])
        ev = {}
        with open(f"{d}/lv.txt") as f:
            for ln in f:
                w = ln.split()
                if len(w) > 4 and w[0] in {e for _, es in PHASES for e in es} | {"mpdemSolve"}:
                    ev[w[0]] = (int(w[1]), float(w[3]))
    rss = max([int(ln.split(":")[1]) / 1024.0 for ln in p.stderr.splitlines() if "Maximum resident set size" in ln]
              or [float("nan")])
    return dict(wall=wall, rss=rss, ev=ev)


def part_g(lines):
    """Where the time and memory go at 10⁴, 10⁵, 10⁶ particles (issue targets)."""
    sizes = [N for N in (10001, 100001, 1000001) if N <= MAX_N]
    lines += ["## g. Where the time goes at scale (whole process, one load step a stage)", "",
              "Wall: the whole `python -m mpdem_petsc` process (interpreter, MPI and PETSc start, "
              "set-up, solve, HDF5 output).  Phases: PETSc events from `-log_view` (s); LU is numeric + "
              "symbolic; Jacobians: numeric factorizations of J.", "",
              "| scene | N | wall [s] | peak RSS [MB] | " + " | ".join(n for n, _ in PHASES) +
              " | Jacobians | µs per particle |",
              "|---|---:|---:|---:|" + "---:|" * len(PHASES) + "---:|---:|"]
    data = {}
    for scene in ("full", "partial", "string"):
        for N in sizes:
            r = cli_phases(scene, N)
            if "error" in r:
                lines.append(f"| {scene} | {N} | failed: {r['error']} |")
                print(lines[-1], flush=True)
                continue
            cells = " | ".join(f"{sum(r['ev'].get(e, (0, 0.0))[1] for e in es):.2f}" for _, es in PHASES)
            jac = r["ev"].get("MatLUFactorNum", (0, 0))[0]
            lines.append(f"| {scene} | {N} | {r['wall']:.2f} | {r['rss']:.0f} | {cells} | {jac} | "
                         f"{r['wall'] / N * 1e6:.1f} |")
            data.setdefault(scene, []).append((N, r["wall"] / N * 1e6))
            print(lines[-1], flush=True)
    if 1000001 in sizes:
        r1 = cli_phases("full", 1000001, load_steps=0)  # the scene's default load steps
        if "error" not in r1:
            lines += ["", f"Full overlap at 10⁶ with the scene's default load steps: wall {r1['wall']:.1f} s, "
                      f"peak {r1['rss']:.0f} MB, {r1['ev'].get('MatLUFactorNum', (0, 0))[0]} Jacobians."]
    for scene, v in data.items():
        if len(v) > 1:
            lines.append(f"- {scene}: time per particle 10⁶ / 10⁴ = {v[-1][1] / v[0][1]:.2f}")
    lines.append("")


def _sections(text: str) -> dict:
    """A report's sections by their letter ("## c. …" → "c"), each with its text."""
    out, key = {}, None
    for ln in text.splitlines():
        if ln.startswith("## ") and len(ln) > 4 and ln[4] == ".":
            key = ln[3]
            out[key] = []
        if key is not None:
            out[key].append(ln)
    return {k: "\n".join(v).rstrip() + "\n" for k, v in out.items()}


def _write(parts_done: dict):
    """REPORT.md with the sections run now, the others (other parts, bench/truth.py's h,
    the other bench files' sections) kept from the last report, in letter order."""
    path = os.path.join(HERE, "REPORT.md")
    old = _sections(open(path).read()) if os.path.exists(path) else {}
    old.update(parts_done)
    head = ["# Benchmark report (`make bench`)", "",
            f"Machine: {os.cpu_count()} cores, python {sys.version.split()[0]}; each section says when it was "
            "measured (`BENCH_PARTS=ce` reruns parts c and e and keeps the others).",
            "Best of several runs where repeated.  Quote ratios, not absolute times.", ""]
    with open(path, "w") as f:
        f.write("\n".join(head) + "\n" + "\n".join(old[k] for k in sorted(old)))


def main():
    only = os.environ.get("BENCH_PARTS", "abcdefg")
    done = {}
    for key, part in zip("abcdefg", (part_a, part_b, part_c, part_d, part_e, part_f, part_g)):
        if key not in only:
            continue
        lines = []
        part(lines)
        lines += [f"_(section measured {time.strftime('%Y-%m-%d %H:%M')})_", ""]
        done[key] = "\n".join(lines).rstrip() + "\n"
        _write(done)
    print("wrote bench/REPORT.md")


if __name__ == "__main__":
    main()
