"""Bench part p (issue 13): strong scaling of the parallel direct solves, the machine's own
ceiling, and the weak-scaling estimate for 10⁸ particles.

    python bench/parallel.py     writes bench/PARALLEL.md and prints its rows
    BENCH_MAX_N=100001           without the 10⁶ runs (each 10⁶ run holds /tmp/big.lock)
    BENCH_REPEAT=2               repetitions of every configuration, interleaved
    BENCH_SIZES=100001,1000001   the particle counts

``part_parallel(lines)`` appends the same section to bench/run.py's report.  Every run is a
whole process (``python -m mpdem_petsc``, full overlap, one load step, ``-log_view``), the
configurations of one size run back to back and the best of the repetitions is kept, so the
ratios compare runs under the same load.  Peak memory is the largest ``Maximum resident set
size`` of ``/usr/bin/time -v`` over the ranks, CPU the largest user + system time of a rank
(insensitive to other processes taking turns on the cores, unlike the wall time).

* ceiling: one serial 10⁵ run alone, then two identical serial runs at once (two processes,
  nothing shared): 2·t_alone / t_pair is the speed-up a perfectly parallel code could reach
  on this machine's two cores;
* strong scaling: 1 rank (natural-order LU), 2 ranks redundant LU (every rank factors the
  whole matrix, the former default), 2 ranks substructured solve (`la.spike`, the default);
* Amdahl: where the 2-rank default's time goes against the 1-rank run (PETSc events);
* 10⁸ estimate: from the measured per-rank costs at 10⁶, the separator sizes and the bytes
  exchanged per application.
"""

import json
import os
import re
import shutil
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
ENV = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
           OMPI_MCA_rmaps_base_oversubscribe="1", PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
MAX_N = int(os.environ.get("BENCH_MAX_N", "1000001"))
REPEAT = int(os.environ.get("BENCH_REPEAT", "2"))
BIG = 200001  # runs above this many particles hold /tmp/big.lock
EVENTS = ("mpdemSetup", "mpdemSolve", "PCSetUp", "PCApply", "MatLUFactorNum", "MatLUFactorSym", "MatSolve",
          "SNESFunctionEval", "SNESJacobianEval", "mpdemOutput", "spikeAnalysis", "spikeLayout", "spikeRefill",
          "spikeFactor", "spikeSchur")
CONFIGS = (("1 rank, LU", 1, []), ("2 ranks, redundant LU", 2, ["-pc_type", "redundant"]),
           ("2 ranks, substructured (default)", 2, []))


def scene_args(N):
    return ["-scene", "full", "-particles", str(N), "-elements", str((N - 1) // 5), "-load_steps", "1", "-quiet",
            "-allow_large_deformation"]


def run(N, ranks, extra, log=True):
    """One whole-process run: wall time, peak RSS per rank [MB], PETSc events (max over ranks)."""
    cmd = ["/usr/bin/time", "-v", sys.executable, "-m", "mpdem_petsc", *scene_args(N), *extra]
    if log:
        cmd += ["-log_view", "-ksp_view"]
    if ranks > 1:
        cmd = [shutil.which("mpiexec") or "mpiexec", "-n", str(ranks)] + cmd
    if N > BIG:
        cmd = ["flock", "/tmp/big.lock"] + cmd
    t = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True, env=ENV, cwd=ROOT)
    wall = time.perf_counter() - t
    # (the ranks' /usr/bin/time reports may interleave: find the numbers, not the lines)
    rss = [int(v) / 1024.0 for v in re.findall(r"Maximum resident set size \(kbytes\): (\d+)", p.stderr)]
    user = [float(v) for v in re.findall(r"User time \(seconds\): ([0-9.]+)", p.stderr)]
    system = [float(v) for v in re.findall(r"System time \(seconds\): ([0-9.]+)", p.stderr)]
    cpu = max((u + s for u, s in zip(user, system)), default=float("nan"))
    ev, count = {}, {}
    for ln in p.stdout.splitlines():
        f = ln.split()
        if len(f) > 4 and f[0] in EVENTS:
            ev[f[0]], count[f[0]] = float(f[3]), int(f[1])
    seps = re.search(r"separators of \[([0-9, ]*)\] rows", p.stdout)
    return dict(wall=wall, rss=max(rss or [float("nan")]), cpu=cpu, events=ev, count=count, ok=p.returncode == 0,
                seps=[int(s) for s in seps.group(1).split(",")] if seps else None,
                error=None if p.returncode == 0 else (p.stderr.strip().splitlines() or ["?"])[-1][:120])


def _cpu_of(stderr: str) -> float:
    return sum(float(v) for v in re.findall(r"(?:User|System) time \(seconds\): ([0-9.]+)", stderr))


def ceiling(N=100001, repeat=REPEAT):
    """One serial run alone, then two identical serial runs at once (two processes, nothing
    shared), best of ``repeat``: wall and CPU time of the single run, of the pair, and of one
    run of the pair."""
    alone, pair, alone_cpu, pair_cpu = [], [], [], []
    cmd = ["/usr/bin/time", "-v", sys.executable, "-m", "mpdem_petsc", *scene_args(N)]
    for _ in range(repeat):
        r = run(N, 1, [], log=False)
        alone.append(r["wall"])
        alone_cpu.append(r["cpu"])
        t = time.perf_counter()
        procs = [subprocess.Popen(cmd, env=ENV, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
                 for _ in range(2)]
        errs = [q.communicate()[1] for q in procs]
        pair.append(time.perf_counter() - t)
        pair_cpu.append(max(_cpu_of(e) for e in errs))
    return dict(alone=min(alone), pair=min(pair), alone_cpu=min(alone_cpu), pair_cpu=min(pair_cpu))


def kernel_ceiling(N, repeat=REPEAT):
    """The local factorization kernel at N: the whole Jacobian's natural-order numeric LU and
    triangular solve, one rank's half alone, and both halves at once (two processes)."""
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        cmd = [shutil.which("mpiexec") or "mpiexec", "-n", "2", sys.executable, os.path.join(HERE, "spike_kernel.py"),
               "dump", d, str(N)]
        if N > BIG:
            cmd = ["flock", "/tmp/big.lock"] + cmd
        subprocess.run(cmd, env=ENV, cwd=ROOT, capture_output=True, check=True)

        def timed(files):
            cmd = [[sys.executable, os.path.join(HERE, "spike_kernel.py"), "time", os.path.join(d, f)] for f in files]
            if N > BIG:
                cmd = [["flock", "-s", "/tmp/big.lock"] + c for c in cmd]
            procs = [subprocess.Popen(c, env=ENV, cwd=ROOT, stdout=subprocess.PIPE, text=True) for c in cmd]
            outs = [q.communicate()[0] for q in procs]
            return [json.loads(next(ln for ln in o.splitlines() if ln.startswith("KERNEL"))[6:]) for o in outs]

        best = {}
        for _ in range(repeat):
            for name, files in (("whole", ["A.bin"]), ("half", ["M0.bin"]), ("pair", ["M0.bin", "M1.bin"])):
                r = timed(files)
                num, sol = max(x["numeric"] for x in r), max(x["solve"] for x in r)
                if name not in best or num < best[name][0]:
                    best[name] = (num, sol)
    return best


def strong_scaling(sizes, repeat=REPEAT):
    """{N: {config name: best run}}, the configurations of one size interleaved."""
    out = {}
    for N in sizes:
        best = {}
        for _ in range(repeat):
            for name, ranks, extra in CONFIGS:
                r = run(N, ranks, extra)
                print(f"  {N} {name}: {r['wall']:.2f} s, {r['rss']:.0f} MB" + ("" if r["ok"] else f" ({r['error']})"),
                      flush=True)
                if name not in best or (r["ok"] and r["wall"] < best[name]["wall"]):
                    best[name] = r
        out[N] = best
    return out


def middle_rank_cost(N=100001, ranks=4):
    """CPU time of the local factorizations of the middle ranks over the end ranks' (the
    arrow of a rank coupled at both ends), from ``-ksp_view`` of a 4-rank run."""
    cpu = nnz = None
    cmd = [shutil.which("mpiexec") or "mpiexec", "-n", str(ranks), sys.executable, "-m", "mpdem_petsc", *scene_args(N),
           "-ksp_view"]
    p = subprocess.run(cmd, capture_output=True, text=True, env=ENV, cwd=ROOT)
    m = re.findall(r"their CPU seconds \[([0-9., ]*)\]", p.stdout)
    z = re.findall(r"factor nonzeros \[([0-9, ]*)\]", p.stdout)
    if m:
        cpu = [float(v) for v in m[-1].split(",")]
        nnz = [int(v) for v in z[-1].split(",")]
    if not cpu:
        return dict(ratio=float("nan"), cpu=None, nnz=None)
    return dict(ratio=max(cpu[1:-1]) / (0.5 * (cpu[0] + cpu[-1])), cpu=cpu, nnz=nnz)


def estimate_1e8(res_1e6, mid, P=100):
    """The time of one Newton iteration (one Jacobian, its factorization, two applications)
    at 10⁸ particles on P ranks of 10⁶ each, from the 10⁶ runs (module docstring): a middle
    rank's costs are the 1-rank 10⁶ run's per call, its factorization × the measured
    middle-rank ratio, its solves × its factor's nonzeros ratio."""
    r1 = res_1e6["1 rank, LU"]
    one, cnt = r1["events"], r1["count"]
    two = res_1e6["2 ranks, substructured (default)"]
    ev2 = two["events"]
    per = lambda k: one.get(k, float("nan")) / max(cnt.get(k, 1), 1)  # noqa: E731
    arrow = mid["ratio"]
    nnz = mid["nnz"] or [1, 1, 1, 1]
    arrow_nnz = max(nnz[1:-1]) / (0.5 * (nnz[0] + nnz[-1]))
    local_factor, local_solve = per("MatLUFactorNum"), per("MatSolve")
    residual, jacobian = per("SNESFunctionEval"), per("SNESJacobianEval")
    seps = two["seps"] or [25]
    g = sum(seps) / len(seps) + 1  # separator rows per boundary (+ a shifted pivot)
    nS = (P - 1) * g
    dense_S = (2.0 / 3.0) * nS ** 3 / 2e10 + nS ** 2 * 8 * 2 / 1e10  # LU at 20 GFlop/s + allreduce of S
    block_S = 2 * (P / 2) * g ** 3 / 2e10 + 7 * 20e-6  # cyclic reduction: log2 P steps of neighbour messages
    apply_comm = 2 * 20e-6 + nS * 8 / 1e10  # two latency-bound exchanges, |S| doubles each
    per_it = residual + jacobian + arrow * local_factor + 2 * (2 * arrow_nnz * local_solve + apply_comm)
    return dict(P=P, g=g, nS=nS, local_factor=local_factor, arrow=arrow, arrow_nnz=arrow_nnz, local_solve=local_solve,
                residual=residual, jacobian=jacobian, dense_S=dense_S, block_S=block_S, apply_comm=apply_comm,
                per_it_block=per_it + block_S, per_it_dense=per_it + dense_S,
                setup_1=res_1e6["1 rank, LU"]["events"].get("mpdemSetup"), setup_2=ev2.get("mpdemSetup"),
                rss_1=res_1e6["1 rank, LU"]["rss"], rss_2=two["rss"])


def part_parallel(lines):
    sizes = [int(n) for n in os.environ.get("BENCH_SIZES", "100001,1000001").split(",") if int(n) <= MAX_N]
    c = ceiling()
    cap, cap_cpu = 2 * c["alone"] / c["pair"], 2 * c["alone_cpu"] / c["pair_cpu"]
    res = strong_scaling(sizes)
    kern = {N: kernel_ceiling(N) for N in sizes}
    lines += ["## p. Parallel direct solve: strong scaling (full overlap, one load step, whole process)", "",
              f"Ceiling of this machine: one serial 10⁵ run alone {c['alone']:.2f} s ({c['alone_cpu']:.2f} s CPU), "
              f"two identical serial runs at once {c['pair']:.2f} s ({c['pair_cpu']:.2f} s CPU each), so two "
              f"perfectly parallel halves run at most **{cap:.2f}×** faster than one ({cap_cpu:.2f}× in CPU time: "
              "the two cores share the memory system and caches).", "",
              "The local kernel itself (natural-order numeric refactorization / one triangular solve, seconds; "
              "`bench/spike_kernel.py`): the whole Jacobian on one rank, one rank's local matrix of the 2-rank "
              "solve alone, and both ranks' at once (the slower):", "",
              "| particles | whole | half alone | both halves at once | kernel speed-up |", "|---:|---:|---:|---:|---:|"]
    for N, k in kern.items():
        lines.append(f"| {N} | {k['whole'][0]:.3f} / {k['whole'][1]:.3f} | {k['half'][0]:.3f} / {k['half'][1]:.3f} | "
                     f"{k['pair'][0]:.3f} / {k['pair'][1]:.3f} | {k['whole'][0] / k['pair'][0]:.2f} |")
    lines += ["",
              "| particles | run | wall [s] | speed-up | CPU per rank [s] | CPU speed-up | set-up [s] | solve [s] | "
              "PC set-up [s] | PC apply [s] | LU numeric [s] | triangular solves [s] | peak RSS per rank [MB] | "
              "memory vs 1 rank |",
              "|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for N, best in res.items():
        ref = best["1 rank, LU"]
        for name, _, _ in CONFIGS:
            r = best[name]
            e = r["events"]
            f = lambda k: f"{e[k]:.2f}" if k in e else "–"  # noqa: E731
            lines.append(f"| {N} | {name}{'' if r['ok'] else ' (failed)'} | {r['wall']:.2f} | "
                         f"{ref['wall'] / r['wall']:.2f} | {r['cpu']:.2f} | {ref['cpu'] / r['cpu']:.2f} | {f('mpdemSetup')} | {f('mpdemSolve')} | {f('PCSetUp')} | "
                         f"{f('PCApply')} | {f('MatLUFactorNum')} | {f('MatSolve')} | {r['rss']:.0f} | "
                         f"{r['rss'] / ref['rss']:.2f} |")
    lines += [""]
    for N, best in res.items():
        e1, e2 = best["1 rank, LU"]["events"], best["2 ranks, substructured (default)"]["events"]
        w1, w2 = best["1 rank, LU"]["wall"], best["2 ranks, substructured (default)"]["wall"]
        rest = lambda w, e: w - e.get("mpdemSetup", 0) - e.get("mpdemSolve", 0)  # noqa: E731
        parts = [("start-up, output, exit", rest(w1, e1), rest(w2, e2)),
                 ("set-up (problem, operators, patterns)", e1.get("mpdemSetup", 0), e2.get("mpdemSetup", 0)),
                 ("PC set-up (factorizations)", e1.get("PCSetUp", 0), e2.get("PCSetUp", 0)),
                 ("PC applications (triangular solves)", e1.get("PCApply", 0), e2.get("PCApply", 0)),
                 ("residuals", e1.get("SNESFunctionEval", 0), e2.get("SNESFunctionEval", 0)),
                 ("Jacobians", e1.get("SNESJacobianEval", 0), e2.get("SNESJacobianEval", 0))]
        parts.append(("rest of the solve (stepper, checks, results)",
                      e1.get("mpdemSolve", 0) - sum(p[1] for p in parts[2:]),
                      e2.get("mpdemSolve", 0) - sum(p[2] for p in parts[2:])))
        lines += [f"Where the time goes at {N} particles (1 rank → 2 ranks, default; max over ranks):", "",
                  "| part | 1 rank [s] | 2 ranks [s] | speed-up |", "|---|---:|---:|---:|"]
        lines += [f"| {k} | {a:.2f} | {b:.2f} | {a / b if b > 0 else float('nan'):.2f} |" for k, a, b in parts]
        lines += [""]
    mid = middle_rank_cost()
    lines += [f"A rank in the middle (4 ranks, 10⁵, `-ksp_view`): local factorizations' CPU seconds per rank "
              f"{mid['cpu']}, factor nonzeros {mid['nnz']}: the middle ranks cost **{mid['ratio']:.1f}×** the end "
              "ranks (the separator their elimination starts beside fills its columns over the whole block).", ""]
    if 1000001 in res:
        est = estimate_1e8(res[1000001], mid)
        lines += ["**10⁸ particles on 100 ranks (10⁶ each), estimated from the 10⁶ runs.**  Per Newton "
                  "iteration a rank refills and factors its own band "
                  f"({est['local_factor']:.2f} s at 10⁶, ×{est['arrow']:.1f} on a middle rank for the separator "
                  "above it, which fills its columns), evaluates its residual "
                  f"({est['residual']:.2f} s) and Jacobian ({est['jacobian']:.2f} s), and each of the two "
                  f"applications costs two local solves ({est['local_solve']:.3f} s each at 10⁶, "
                  f"×{est['arrow_nnz']:.1f} for the middle rank's larger factor) and one allreduce of "
                  f"|S| = {est['nS']:.0f} numbers (separators of {est['g']:.0f} rows per boundary, measured). "
                  f"With S factored densely and redundantly, as implemented then (issue 13; since issue 22 it is not, section q), S alone costs {est['dense_S']:.2f} s "
                  f"per Jacobian (its (2/3)|S|³ flops), so ≈ {est['per_it_dense']:.1f} s per iteration; with "
                  f"S's block-tridiagonal structure (block cyclic reduction, log₂P neighbour steps) "
                  f"{est['block_S'] * 1e3:.1f} ms, so ≈ {est['per_it_block']:.1f} s per iteration, the 10⁶ serial "
                  "cost: weak scaling holds for the solve.  It does not hold for the set-up as written: "
                  f"{est['setup_1']:.1f} s on 1 rank and {est['setup_2']:.1f} s on 2 at 10⁶, peak memory "
                  f"{est['rss_1']:.0f} and {est['rss_2']:.0f} MB per rank: the replicated part (global arrays "
                  "of the layout and the storage order, built on every rank) grows with the total N.", ""]
    lines += ["Methods: `bench/parallel.py`; solver: `mpdem_petsc/la/spike.py` (docs/guide/parallel.md).", ""]
    return res


def main():
    lines = ["# Parallel direct solve (`python bench/parallel.py`)", "",
             f"Machine: {os.cpu_count()} cores, python {sys.version.split()[0]}; generated "
             f"{time.strftime('%Y-%m-%d %H:%M')}; best of {REPEAT} interleaved repetitions.", ""]
    res = part_parallel(lines)
    path = os.path.join(HERE, "PARALLEL.md")
    old = open(path).read() if os.path.exists(path) else ""
    keep = old.find("\n## q. ")  # section q is bench/separators.py's: kept as it is
    with open(path, "w") as f:
        f.write("\n".join(lines) + "\n" + (old[keep:] if keep >= 0 else ""))
    with open(os.path.join(HERE, "parallel.json"), "w") as f:
        json.dump({str(k): v for k, v in res.items()}, f, indent=1)
    print("wrote bench/PARALLEL.md")


if __name__ == "__main__":
    main()
