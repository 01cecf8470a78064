"""Bench part l (issue 22): whole-process time and memory at scale, side by side with a plain
scipy.sparse code of eq. 122 (bench/scipy_eq122.py), strong and weak scaling, against the
issue's targets.

    python bench/scale.py                    the full run list (below), repeat 3
    python bench/scale.py --sizes 10001,100001 --ranks 1 --repeat 2 --no-default --no-weak
                                             a quick run (no 10⁶)

Writes section "l. Scale (issue 22)" of bench/REPORT.md (the other sections kept), the raw
numbers of every run to bench/scale.json, and the weak-scaling projection to 10⁸ particles on
100 ranks (section r of bench/PARALLEL.md, `bench/projection.py`) when the runs it needs were
made.

Every run is a whole process (interpreter, imports, MPI, set-up, solve, output), full overlap
``-scene full -particles N -elements (N-1)/5 -allow_large_deformation`` with one load step a
stage (``-load_steps 1``) or the scene's default (4), mpdem_petsc writing its results file
(``-output``) and the scipy code its answer (npz).  The runs of one size are interleaved
(mpdem, scipy, at the largest size the 2-rank run, the weak-scaling run and the other rank
counts, then mpdem with the default load steps), ``--repeat`` times, and the medians are
reported; as soon as a scipy answer and a one-rank results file of the same size exist they are
compared field by field (bench/scipy_eq122.py compare).  bench/scale.json is rewritten after
every run: ``--resume`` keeps its runs and makes only the missing ones, ``--from-json`` writes
the report from it without running anything (``--note`` adds a sentence, e.g. the machine's
load), ``--out`` writes another file.

* wall: ``/usr/bin/time -v``'s elapsed time of the whole command (of ``mpiexec`` for the
  parallel runs), peak memory: its ``Maximum resident set size`` of every rank (each rank runs
  under its own ``/usr/bin/time -v`` inside ``mpiexec``): the largest is "peak per rank";
* phases: the PETSc events of ``-log_view`` (max over ranks): ``mpdemSetup`` and every other
  ``mpdem*`` and ``spike*`` event, residuals, Jacobians, factorizations, triangular solves;
  the MPI message counts and lengths PETSc logs (its own messages: the ghost scatters; the
  SpikePC's mpi4py exchanges are not in that count, bench/projection.py counts them from the
  structure); the separator sizes from ``-ksp_view``;
* every run with more than ``BIG`` particles holds ``flock /tmp/big.lock`` (other jobs run 10⁶
  on the same machine); the lock is taken per run, the time waiting for it is not measured.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)
ENV = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
           OMPI_MCA_rmaps_base_oversubscribe="1", PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
BIG = 200001
LOCK = "/tmp/big.lock"
HEADING = "## l. Scale (issue 22)"
GB = 1024.0  # MB per GB (RSS in MB of 2^20 bytes)
TIME_RE = re.compile(r"Command being timed: \"(.*?)\"(.*?)Exit status: (\d+)", re.S)
CORE = ("SNESFunctionEval", "SNESJacobianEval", "MatLUFactorNum", "MatLUFactorSym", "MatSolve", "PCSetUp", "PCApply",
        "KSPSolve", "VecScatterBegin")


def _rusage(stderr: str) -> list[dict]:
    """Every ``/usr/bin/time -v`` report in ``stderr``: its command, wall [s], peak RSS [MB],
    CPU [s] (user + system), exit status."""
    out = []
    for cmd, body, status in TIME_RE.findall(stderr):
        wall = re.search(r"Elapsed \(wall clock\) time \(h:mm:ss or m:ss\): ([0-9:.]+)", body).group(1)
        secs = sum(float(v) * 60**i for i, v in enumerate(reversed(wall.split(":"))))
        rss = int(re.search(r"Maximum resident set size \(kbytes\): (\d+)", body).group(1)) / 1024.0
        cpu = sum(float(v) for v in re.findall(r"(?:User|System) time \(seconds\): ([0-9.]+)", body))
        out.append(dict(cmd=cmd, wall=secs, rss=rss, cpu=cpu, status=int(status)))
    return out


def _log_view(path: str) -> dict:
    """Events (count, max time) of every mpdem*, spike* and CORE event, and the MPI totals."""
    ev, mpi = {}, {}
    if not os.path.exists(path):
        return dict(events=ev, mpi=mpi)
    with open(path) as f:
        for ln in f:
            w = ln.split()
            if len(w) > 10 and (w[0].startswith(("mpdem", "spike")) or w[0] in CORE):
                try:
                    ev[w[0]] = dict(count=int(w[1]), time=float(w[3]), messages=float(w[7]), length=float(w[8]),
                                    reductions=float(w[9]))
                except ValueError:
                    pass
            m = re.match(r"MPI (Msg Count|Msg Len \(bytes\)|Reductions):\s+(.*)", ln)
            if m:
                mpi[m.group(1)] = [float(v) for v in m.group(2).split()]
    return dict(events=ev, mpi=mpi)


def _locked(cmd: list[str], N: int) -> list[str]:
    return (["flock", LOCK] + cmd) if N > BIG else cmd


def run_mpdem(N: int, ranks: int = 1, load_steps: int | None = 1, keep: str | None = None) -> dict:
    """One whole-process run of mpdem_petsc: wall, peak RSS per rank, events, separators;
    its results file kept at ``keep`` if given."""
    with tempfile.TemporaryDirectory() as d:
        out = keep or os.path.join(d, "r.h5")
        py = ["/usr/bin/time", "-v", sys.executable, "-m", "mpdem_petsc", "-scene", "full", "-particles", str(N),
              "-elements", str((N - 1) // 5), "-quiet", "-allow_large_deformation", "-output", out,
              "-log_view", f":{d}/lv.txt"]
        if load_steps:
            py += ["-load_steps", str(load_steps)]
        if ranks > 1:
            py = ["/usr/bin/time", "-v", shutil.which("mpiexec") or "mpiexec", "-n", str(ranks)] + py + ["-ksp_view"]
        p = subprocess.run(_locked(py, N), capture_output=True, text=True, env=ENV, cwd=ROOT)
        lv = _log_view(f"{d}/lv.txt")
    ru = _rusage(p.stderr)
    whole = next((r for r in ru if "mpiexec" in r["cmd"]), ru[-1] if ru else None)
    ranks_ru = [r for r in ru if "mpiexec" not in r["cmd"]]
    seps = re.search(r"separators of \[([0-9, ]*)\] rows", p.stdout)
    cpu = re.findall(r"their CPU seconds \[([0-9., ]*)\]", p.stdout)
    nnz = re.findall(r"factor nonzeros \[([0-9, ]*)\]", p.stdout)
    return dict(code="mpdem_petsc", N=N, ranks=ranks, load_steps=load_steps or "default", ok=p.returncode == 0,
                loadavg=os.getloadavg()[0],
                error=None if p.returncode == 0 else (p.stderr.strip().splitlines() or ["?"])[-1][:160],
                wall=whole["wall"] if whole else float("nan"), rss_ranks=[r["rss"] for r in ranks_ru],
                rss=max([r["rss"] for r in ranks_ru] or [float("nan")]), cpu_ranks=[r["cpu"] for r in ranks_ru],
                seps=[int(s) for s in seps.group(1).split(",")] if seps and seps.group(1).strip() else None,
                factor_cpu=[float(v) for v in cpu[-1].split(",")] if cpu else None,
                factor_nnz=[int(v) for v in nnz[-1].split(",")] if nnz else None, **lv)


def run_scipy(N: int, load_steps: int | None = 1, keep: str | None = None) -> dict:
    """One whole-process run of bench/scipy_eq122.py."""
    cmd = ["/usr/bin/time", "-v", sys.executable, os.path.join(HERE, "scipy_eq122.py"), "solve", str(N),
           str((N - 1) // 5), str(load_steps or 0)] + ([keep] if keep else [])
    p = subprocess.run(_locked(cmd, N), capture_output=True, text=True, env=ENV, cwd=ROOT)
    ru = _rusage(p.stderr)
    line = [ln for ln in p.stdout.splitlines() if ln.startswith("SCIPY")]
    r = dict(code="scipy", N=N, ranks=1, load_steps=load_steps or "default", ok=p.returncode == 0 and bool(line),
             loadavg=os.getloadavg()[0],
             error=None if line else (p.stderr.strip().splitlines() or ["?"])[-1][:160],
             wall=ru[-1]["wall"] if ru else float("nan"), rss=ru[-1]["rss"] if ru else float("nan"))
    if line:
        r.update(json.loads(line[0][5:]))
    return r


def compare(answer: str, results: str) -> dict | None:
    p = subprocess.run([sys.executable, os.path.join(HERE, "scipy_eq122.py"), "compare", answer, results],
                       capture_output=True, text=True, env=ENV, cwd=ROOT)
    line = [ln for ln in p.stdout.splitlines() if ln.startswith("COMPARE")]
    return json.loads(line[0][7:]) if line else dict(error=(p.stderr.strip().splitlines() or ["?"])[-1][:160])


def configurations(args) -> list[tuple]:
    """(label, N, kind, ranks, load_steps) of the run list, grouped by size."""
    out = []
    for N in args.sizes:
        out.append(("mpdem_petsc", N, "mpdem", 1, 1))
        if not args.no_scipy:
            out.append(("scipy", N, "scipy", 1, 1))
        if N == max(args.sizes):
            for k in args.ranks:
                if k > 1:
                    out.append((f"mpdem_petsc, {k} ranks", N, "mpdem", k, 1))
                if (k == 2 or k == max(args.ranks)) and args.weak and not any("(weak)" in c[0] for c in out):
                    Nw, kw = args.weak
                    out.append((f"mpdem_petsc, {kw} ranks (weak)", Nw, "mpdem", kw, 1))
        if not args.no_default:
            out.append(("mpdem_petsc, default load steps", N, "mpdem", 1, None))
    return out


def measure(args, prior: dict | None = None) -> dict:
    """Every configuration ``args.repeat`` times, the sizes one after the other and the
    configurations of a size interleaved; the scipy answer compared with mpdem_petsc's as soon as
    both exist.  With ``prior`` (``--resume``: bench/scale.json) the runs made are kept and
    only the missing ones run."""
    runs = dict(prior["runs"]) if prior else {}
    comparisons = dict(prior.get("comparisons", {})) if prior else {}
    confs = configurations(args)
    keep = tempfile.mkdtemp(prefix="scale")
    top = max(args.sizes)
    t0 = time.perf_counter()
    for N in sorted(args.sizes):
        # the weak-scaling run goes with the largest size's round: an interrupted run still has
        # every configuration of it measured as often as the others
        mine = [c for c in confs if c[1] == N or (N == top and c[1] not in args.sizes)]
        a, b = os.path.join(keep, f"scipy{N}.npz"), os.path.join(keep, f"mpdem{N}.h5")
        for rep in range(args.repeat):
            for label, Nc, kind, ranks, steps in mine:
                key = f"{label} @ {Nc}"
                if len(runs.get(key, [])) > rep:
                    continue
                want = str(Nc) not in comparisons and ranks == 1 and steps == 1
                ans = (a if kind == "scipy" else b) if want and not os.path.exists(a if kind == "scipy" else b) \
                    else None
                r = run_mpdem(Nc, ranks, steps, ans) if kind == "mpdem" else run_scipy(Nc, steps, ans)
                runs.setdefault(key, []).append(r)
                print(f"  {label} @ {Nc} [{rep + 1}/{args.repeat}]: {r['wall']:.2f} s, {r['rss']:.0f} MB"
                      + ("" if r["ok"] else f" FAILED {r['error']}"), flush=True)
                if os.path.exists(a) and os.path.exists(b) and str(N) not in comparisons:
                    comparisons[str(N)] = compare(a, b)
                    print(f"  scipy vs mpdem_petsc @ {N}: {comparisons[str(N)].get('max', comparisons[str(N)])}",
                          flush=True)
                    for f in (a, b):
                        os.remove(f)
                _partial(args, runs, comparisons, t0)
    shutil.rmtree(keep, ignore_errors=True)
    return dict(runs=runs, comparisons=comparisons)


def _commit() -> str:
    """The measured tree's commit (and whether mpdem_petsc/ differs from it)."""
    git = lambda *a: subprocess.run(["git", "-C", ROOT, *a], capture_output=True, text=True).stdout.strip()  # noqa: E731
    return git("rev-parse", "--short", "HEAD") + (" + local changes" if git("status", "--porcelain", "mpdem_petsc") else "")


def _partial(args, runs, comparisons, t0):
    """bench/scale.json after every run (``--from-json`` reports what an interrupted run has)."""
    data = dict(runs=runs, comparisons={str(k): v for k, v in comparisons.items()}, partial=True,
                args=dict(sizes=args.sizes, ranks=args.ranks, repeat=args.repeat, weak=args.weak,
                          date=time.strftime("%Y-%m-%d %H:%M"), seconds=time.perf_counter() - t0, commit=_commit()))
    with open(args.out, "w") as f:
        json.dump(data, f, indent=1)


def median(runs: list[dict], key) -> float:
    vals = [key(r) for r in runs if r.get("ok")]
    vals = [v for v in vals if v == v]
    return statistics.median(vals) if vals else float("nan")


def summary(data: dict) -> dict:
    """Medians of every configuration: wall, peak per rank, set-up, the events."""
    out = {}
    for name, rs in data["runs"].items():
        ok = [r for r in rs if r.get("ok")]
        s = dict(n=len(rs), ok=len(ok), wall=median(rs, lambda r: r["wall"]), rss=median(rs, lambda r: r["rss"]),
                 walls=[round(r["wall"], 3) for r in rs], errors=[r["error"] for r in rs if not r.get("ok")])
        if rs and rs[0]["code"] == "mpdem_petsc":
            names = sorted({e for r in ok for e in r["events"]})
            s["events"] = {e: median(ok, lambda r, e=e: r["events"].get(e, {}).get("time", float("nan")))
                           for e in names}
            s["counts"] = {e: max(r["events"].get(e, {}).get("count", 0) for r in ok) for e in names}
            s["rss_ranks"] = [statistics.median(v) for v in zip(*[r["rss_ranks"] for r in ok])] if ok else []
            s["seps"] = next((r["seps"] for r in ok if r["seps"]), None)
            s["factor_cpu"] = next((r["factor_cpu"] for r in ok if r["factor_cpu"]), None)
            s["factor_nnz"] = next((r["factor_nnz"] for r in ok if r["factor_nnz"]), None)
            s["mpi"] = next((r["mpi"] for r in ok if r["mpi"]), {})
            s["scatter"] = next((r["events"].get("VecScatterBegin") for r in ok if "VecScatterBegin" in r["events"]), None)
        else:
            s["setup"] = median(rs, lambda r: r.get("setup", float("nan")))
            s["solve"] = median(rs, lambda r: r.get("solve", float("nan")))
            s["its"] = next((r.get("its") for r in ok), None)
        out[name] = s
    return out


def fmt(v, unit=""):
    if v is None or v != v:
        return "–"
    return f"{v:.3g}{unit}" if abs(v) < 100 else f"{v:.0f}{unit}"


def targets(S: dict, data: dict, sizes: list[int]) -> list[tuple]:
    """(target, measured, limit, 'le'|'ge') of the issue's Targets paragraph that this run
    measured, in the issue's order."""
    g = lambda name, key="wall": S.get(name, {}).get(key, float("nan"))  # noqa: E731
    N6 = 1000001
    T = []
    t1, r1, sc = g(f"mpdem_petsc @ {N6}"), g(f"mpdem_petsc @ {N6}", "rss"), g(f"scipy @ {N6}")
    if f"mpdem_petsc @ {N6}" in S:
        T += [("10⁶, one load step: whole process ≤ 9 s", t1, 9.0, "le", "s"),
              ("10⁶, one load step: peak memory ≤ 2.5 GB", r1 / GB, 2.5, "le", "GB")]
        if f"scipy @ {N6}" in S:
            T.append(("10⁶: ≥ 10× faster than the scipy code (scipy time / mpdem_petsc time)", sc / t1, 10.0, "ge", "×"))
        if f"mpdem_petsc, default load steps @ {N6}" in S:
            T.append(("10⁶, default load steps ≤ 1.3× one load step", g(f"mpdem_petsc, default load steps @ {N6}") / t1,
                      1.3, "le", "×"))
    for N, lim in ((100001, 1.2), (10001, 0.5)):
        if f"mpdem_petsc @ {N}" in S:
            T.append((f"{N - 1:.0e} (N = {N}) ≤ {lim} s".replace("1e+05", "10⁵").replace("1e+04", "10⁴"),
                      g(f"mpdem_petsc @ {N}"), lim, "le", "s"))
    if f"mpdem_petsc @ {N6}" in S:
        T.append(("set-up (mpdemSetup) ≤ 1.5 s at 10⁶", S[f"mpdem_petsc @ {N6}"]["events"].get("mpdemSetup"), 1.5, "le",
                  "s"))
    for N in sizes:
        c = data["comparisons"].get(str(N))
        if c and "max" in c:
            lim = 1e-8 if N >= 1000001 else 1e-10
            T.append((f"N = {N}: answer agrees with the scipy code per field ≤ {lim:g} (the trust issue's tolerance)",
                      max(c["max"].values()), lim, "le", ""))
    for k, lim in ((2, 0.55), (4, 0.3)):
        name = f"mpdem_petsc, {k} ranks @ {N6}"
        if name in S and f"mpdem_petsc @ {N6}" in S:
            T.append((f"10⁶ on {k} ranks: peak per rank ≤ {lim}× the 1-rank peak", S[name]["rss"] / r1, lim, "le", "×"))
    if f"mpdem_petsc, 2 ranks @ {N6}" in S:
        T.append(("strong scaling at 10⁶: 2 ranks ≥ 1.6× one rank", t1 / g(f"mpdem_petsc, 2 ranks @ {N6}"), 1.6, "ge",
                  "×"))
    weak = [k for k in S if "(weak)" in k]
    if weak and f"mpdem_petsc @ {N6}" in S:
        T.append((f"weak scaling: {weak[0].split(' @ ')[1]} on {weak[0].split(', ')[1].split(' ')[0]} ranks within 1.3× "
                  "of 10⁶ on one", g(weak[0]) / t1, 1.3, "le", "×"))
    return T


def section(data: dict, S: dict, args) -> list[str]:
    lines = [HEADING, "",
             f"`python bench/scale.py` (measured {getattr(args, 'date', None) or time.strftime('%Y-%m-%d %H:%M')} on "
             f"{data.get('args', {}).get('commit') or _commit()}; sizes {', '.join(map(str, args.sizes))}, "
             f"ranks {', '.join(map(str, args.ranks))}, medians of {args.repeat} interleaved whole-process runs in one "
             "sitting; raw numbers: bench/scale.json).  Full overlap, `-scene full -particles N -elements (N-1)/5 "
             "-load_steps 1 -allow_large_deformation -output r.h5`; the scipy code is bench/scipy_eq122.py (float64 "
             "Newton, a fresh `splu` every iteration, the same load path; its answer saved as npz).  Wall: "
             "`/usr/bin/time -v` of the whole command; peak: the largest rank's maximum resident set size; "
             "phases: `-log_view` (max over ranks).  The 10⁶ runs held /tmp/big.lock (the machine is shared: "
             "compare within the table)." + (
                 "  **Interrupted**: the run list was not completed (the deadline of the sitting); each row's "
                 "median is over the runs listed in it." if data.get("partial") else "") +
             (f"  {args.note}" if getattr(args, "note", None) else ""), "",
             "| code | N | ranks | load steps | wall [s] | peak per rank [MB] | runs' walls [s] | set-up [s] | "
             "solve [s] | output [s] | residuals | LU numeric (n) | LU symbolic (n) | triangular solves |",
             "|---|---:|---:|---|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|"]
    for name, s in S.items():
        r0 = data["runs"][name][0]
        walls = ", ".join(f"{w:.2f}" for w in s["walls"]) + (f" ({s['n'] - s['ok']} failed)" if s["ok"] < s["n"] else "")
        if r0["code"] == "mpdem_petsc":
            e, c = s["events"], s["counts"]
            ec = lambda k: f"{fmt(e.get(k))} ({c.get(k, 0)})" if k in e else "–"  # noqa: E731
            cells = [fmt(e.get("mpdemSetup")), fmt(e.get("mpdemSolve")), fmt(e.get("mpdemOutput")),
                     ec("SNESFunctionEval"), ec("MatLUFactorNum") if "MatLUFactorNum" in e else ec("spikeFactor"),
                     ec("MatLUFactorSym"), ec("MatSolve")]
            rss = fmt(s["rss"]) + (f" ({', '.join(f'{v:.0f}' for v in s['rss_ranks'])})" if len(s["rss_ranks"]) > 1
                                    else "")
        else:
            cells = [fmt(s["setup"]), fmt(s["solve"]), "–", "–", f"({sum(s['its'] or [])})", "–", "–"]
            rss = fmt(s["rss"])
        lines.append(f"| {r0['code']} | {r0['N']} | {r0['ranks']} | {r0['load_steps']} | {fmt(s['wall'])} | {rss} | "
                     f"{walls} | " + " | ".join(cells) + " |")
    errs = [(n, e) for n, s in S.items() for e in s["errors"]]
    if errs:
        lines += [""] + [f"- failed run: {n}: {e}" for n, e in errs[:6]]
    lines += ["", "For mpdem_petsc: set-up = `mpdemSetup`, solve = `mpdemSolve`, output = `mpdemOutput`; residuals "
              "`SNESFunctionEval`, LU numeric `MatLUFactorNum` (on several ranks `spikeFactor`, the local "
              "factorizations), symbolic `MatLUFactorSym`, triangular solves `MatSolve`: time (calls).  For the "
              "scipy code: set-up = scene and constant blocks, solve = the load path, LU numeric = its "
              "factorizations (one per Newton iteration).", ""]
    mp = [(n, s) for n, s in S.items() if data["runs"][n][0]["code"] == "mpdem_petsc" and s["events"]]
    if mp:
        lines += ["Every mpdem* and spike* event of `-log_view` (median time [s] and calls):", "",
                  "| run | " + " | ".join(("events",)) + " |", "|---|---|"]
        for n, s in mp:
            ev = ", ".join(f"{k} {fmt(v)} ({s['counts'][k]})" for k, v in s["events"].items()
                           if k.startswith(("mpdem", "spike")))
            lines.append(f"| {n} | {ev} |")
        lines.append("")
    if data["comparisons"]:
        lines += ["The scipy code's answer against mpdem_petsc's results file (one load step a stage, both stage "
                  "ends): the largest difference of each field over both recorded steps, relative to the field's "
                  "largest magnitude in the results file:", "",
                  "| N | qx | qy | ω | u | v | θ | v_mid | scipy time / mpdem_petsc time |",
                  "|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for N, c in data["comparisons"].items():
            ratio = S.get(f"scipy @ {N}", {}).get("wall", float("nan")) / S.get(f"mpdem_petsc @ {N}", {}).get(
                "wall", float("nan"))
            if "max" in c:
                lines.append(f"| {N} | " + " | ".join(f"{c['max'][k]:.1e}" for k in
                                                     ("qx", "qy", "omega", "u", "v", "theta", "v_mid")) +
                             f" | {ratio:.2f} |")
            else:
                lines.append(f"| {N} | comparison failed: {c.get('error')} |")
        lines += ["", "Both are float64 solves of the same equations; bench part f measures mpdem_petsc against "
                  "the extended-precision reference (tests/eq122.py), which these differences match in size.", ""]
    T = targets(S, data, args.sizes)
    if T:
        lines += ["Against the issue's targets (factor: measured / target for an upper bound, target / measured "
                  "for a lower bound; ≤ 1 is met):", "",
                  "| target | measured | verdict | factor |", "|---|---:|---|---:|"]
        for name, v, lim, kind, unit in T:
            ok = v == v and (v <= lim if kind == "le" else v >= lim)
            factor = v / lim if kind == "le" else lim / v if v else float("inf")
            val = f"{v:.2e}" if unit == "" else f"{v:.2f} {unit}".strip()
            lines.append(f"| {name} | {val} | {'met' if ok else '**missed**'} | {factor:.2g} |")
        lines += ["", "Not measured here: the dynamics targets (bench/DYNAMICS.md, `make bench-dynamics`) and the "
                  "accuracy against the extended-precision reference (part f).  The weak-scaling projection to 10⁸ "
                  "particles is bench/PARALLEL.md section r.", ""]
    return lines


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ints = lambda s: [int(v) for v in s.split(",") if v]  # noqa: E731
    ap.add_argument("--sizes", type=ints, default=[10001, 100001, 1000001])
    ap.add_argument("--ranks", type=ints, default=[1, 2, 4], help="rank counts at the largest size")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--weak", default="2000001:2", help="N:ranks of the weak-scaling run ('' for none)")
    ap.add_argument("--no-weak", action="store_true")
    ap.add_argument("--no-default", action="store_true", help="no runs with the default load steps")
    ap.add_argument("--no-scipy", action="store_true")
    ap.add_argument("--no-report", action="store_true", help="bench/scale.json only")
    ap.add_argument("--from-json", action="store_true", help="no runs: the report from bench/scale.json")
    ap.add_argument("--resume", action="store_true", help="keep the runs of bench/scale.json, make the missing ones")
    ap.add_argument("--out", default=os.path.join(HERE, "scale.json"), help="the JSON file (default bench/scale.json)")
    ap.add_argument("--note", help="a sentence for the section's header (e.g. the machine's load)")
    args = ap.parse_args(argv)
    args.weak = None if args.no_weak or not args.weak else tuple(int(v) for v in args.weak.split(":"))
    if args.from_json:
        with open(args.out) as f:
            data = json.load(f)
        for k in ("sizes", "ranks", "repeat", "date"):
            setattr(args, k, data["args"][k])
        args.weak = tuple(data["args"]["weak"]) if data["args"].get("weak") else None
    else:
        t = time.perf_counter()
        prior = None
        if args.resume and os.path.exists(args.out):
            with open(args.out) as f:
                prior = json.load(f)
        data = measure(args, prior)
        data["args"] = dict(sizes=args.sizes, ranks=args.ranks, repeat=args.repeat, weak=args.weak,
                            date=time.strftime("%Y-%m-%d %H:%M"), seconds=time.perf_counter() - t, commit=_commit())
    S = summary(data)
    data["summary"] = S
    with open(args.out, "w") as f:
        json.dump(data, f, indent=1)
    if not args.no_report:
        from report_section import write_section

        write_section(HEADING, section(data, S, args))
        import projection

        projection.write(data)
        with open(args.out, "w") as f:
            json.dump(data, f, indent=1)
    print("wrote bench/scale.json" + ("" if args.no_report else " and section l of bench/REPORT.md"))


if __name__ == "__main__":
    main()
