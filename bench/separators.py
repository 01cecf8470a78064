"""Bench part q (issue 22): the minimum separators and the block-tridiagonal separator system
of `la.spike` at 10⁶ particles on 1, 2 and 4 ranks, against the one-sided separators and the
dense redundant S of before (the code of another checkout, ``BENCH_BEFORE``).

    flock /tmp/big.lock python bench/separators.py     (the whole series holds the lock: one sitting)
    BENCH_BEFORE=/path/to/checkout                      the code to compare with (default: none)
    BENCH_BEFORE_RANKS=2,4                              the rank counts it runs on
    BENCH_REPEAT=3  BENCH_N=1000001  BENCH_RANKS=1,2,4

Every run is a whole process (``python -m mpdem_petsc``, full overlap, one load step,
``-log_view -ksp_view``); the configurations run interleaved, ``BENCH_REPEAT`` times, and the
median of each is reported: wall time, the largest peak RSS of a rank, the PETSc events (max
over ranks) and, from ``-ksp_view``, the separators, each rank's factor nonzeros and
factorization CPU seconds.  4 ranks on this 2-core machine are oversubscribed (two processes
per core): their wall time is not a scaling figure, their per-rank factor sizes and CPU
seconds are.  Writes bench/separators.json and section q of bench/PARALLEL.md.
"""

import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
REPEAT = int(os.environ.get("BENCH_REPEAT", "3"))
N = int(os.environ.get("BENCH_N", "1000001"))
RANKS = [int(r) for r in os.environ.get("BENCH_RANKS", "1,2,4").split(",")]
BEFORE = os.environ.get("BENCH_BEFORE")
BEFORE_RANKS = [int(r) for r in os.environ.get("BENCH_BEFORE_RANKS", "2,4").split(",")]
EVENTS = ("mpdemSetup", "mpdemSolve", "PCSetUp", "PCApply", "MatLUFactorNum", "MatSolve", "spikeAnalysis",
          "spikeLayout", "spikeRefill", "spikeFactor", "spikeWait", "spikeSchur", "spikeSweep")
HEADING = "## q. Minimum separators and the block-tridiagonal separator system (issue 22)"


#: memory a run at 10⁶ needs free before it starts [GB] (other processes share the machine)
NEED_GB = {1: 7.0, 2: 10.0, 4: 13.0}


def available_gb() -> float:
    with open("/proc/meminfo") as f:
        return next(int(ln.split()[1]) for ln in f if ln.startswith("MemAvailable")) / 2**20


def wait_for_memory(ranks, timeout=900.0) -> bool:
    need = NEED_GB.get(ranks, 3.5 * ranks) * N / 1000001
    t = time.time()
    while available_gb() < need:
        if time.time() - t > timeout:
            return False
        time.sleep(5)
    return True


def run(root, ranks):
    """One whole-process run of the code at ``root``: wall, peak RSS per rank [MB], events."""
    if not wait_for_memory(ranks):
        return dict(wall=float("nan"), rss=float("nan"), events={}, ok=False, seps=None, nnz=None, factor_cpu=None,
                    error=f"not run: less than {NEED_GB.get(ranks)} GB free for {ranks} ranks")
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               OMPI_MCA_rmaps_base_oversubscribe="1", PYTHONPATH=root)
    cmd = ["/usr/bin/time", "-v", sys.executable, "-m", "mpdem_petsc", "-scene", "full", "-particles", str(N),
           "-elements", str((N - 1) // 5), "-load_steps", "1", "-quiet", "-allow_large_deformation",
           "-log_view", "-ksp_view"]
    if ranks > 1:
        cmd = [shutil.which("mpiexec") or "mpiexec", "-n", str(ranks)] + cmd
    t = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=root)
    wall = time.perf_counter() - t
    rss = [int(v) / 1024.0 for v in re.findall(r"Maximum resident set size \(kbytes\): (\d+)", p.stderr)]
    ev = {}
    for ln in p.stdout.splitlines():
        f = ln.split()
        if len(f) > 4 and f[0] in EVENTS:
            ev[f[0]] = float(f[3])
    grab = lambda pat: [re.findall(pat, p.stdout)[-1]] if re.findall(pat, p.stdout) else []  # noqa: E731
    lst = lambda s: [float(x) for x in s.split(",")] if s.strip() else []  # noqa: E731
    seps = grab(r"separators of \[([0-9, ]*)\] rows")
    nnz = grab(r"factor nonzeros \[([0-9, ]*)\]")
    cpu = grab(r"their CPU seconds \[([0-9., ]*)\]")
    schur = re.findall(r"blocks of \[([0-9, ]*)\] rows, (\d+) numbers on rank 0; its CPU seconds: block LU "
                       r"([0-9.]+), (\d+) sweeps ([0-9.]+)", p.stdout)
    return dict(wall=wall, rss=max(rss or [float("nan")]), events=ev, ok=p.returncode == 0,
                seps=[int(x) for x in lst(seps[0])] if seps else None, nnz=[int(x) for x in lst(nnz[0])] if nnz else None,
                factor_cpu=lst(cpu[0]) if cpu else None,
                schur=dict(blocks=[int(x) for x in lst(schur[-1][0])], stored=int(schur[-1][1]),
                           lu_cpu=float(schur[-1][2]), sweeps=int(schur[-1][3]), sweep_cpu=float(schur[-1][4]))
                if schur else None,
                error=None if p.returncode == 0 else (p.stderr.strip().splitlines() or ["?"])[-1][:160])


def median_of(runs):
    ok = [r for r in runs if r["ok"]]
    if not ok:
        return dict(runs[0], n=0)
    med = lambda xs: statistics.median(xs)  # noqa: E731
    keys = set().union(*(r["events"] for r in ok))
    out = dict(ok[0], wall=med([r["wall"] for r in ok]), rss=med([r["rss"] for r in ok]), n=len(ok),
               walls=[round(r["wall"], 2) for r in ok],
               events={k: med([r["events"].get(k, 0.0) for r in ok]) for k in sorted(keys)})
    if ok[0]["factor_cpu"]:
        out["factor_cpu"] = [med(c) for c in zip(*(r["factor_cpu"] for r in ok if r["factor_cpu"]))]
    return out


def configs():
    out = [(f"{r} rank{'s' if r > 1 else ''}", ROOT, r) for r in RANKS]
    if BEFORE:
        out += [(f"{r} ranks, before", BEFORE, r) for r in BEFORE_RANKS]
    return out


def section(res):
    ev_cols = ("mpdemSetup", "mpdemSolve", "PCSetUp", "PCApply", "spikeAnalysis", "spikeRefill", "spikeFactor",
               "spikeWait", "spikeSchur", "spikeSweep")
    one = res.get("1 rank")
    lines = [HEADING, "", f"`flock /tmp/big.lock python bench/separators.py` ({time.strftime('%Y-%m-%d %H:%M')} UTC): "
             f"full overlap, {N} particles, one load step, whole process, median of {REPEAT} interleaved runs "
             f"in one sitting holding the lock; *before* = the one-sided separators and the dense redundant S "
             f"(the previous commit).  This machine has 2 cores: **4 ranks are oversubscribed** (two processes per "
             "core), so their wall times are not scaling figures; their factor sizes and per-rank CPU seconds are.  "
             "Events in seconds, max over ranks.", "",
             "| run | wall [s] | vs 1 rank | peak RSS per rank [MB] | separators | " + " | ".join(ev_cols)
             + " | factor nonzeros per rank | factorization CPU per rank [s] |",
             "|---|---:|---:|---:|---|" + "---:|" * len(ev_cols) + "---|---|"]
    for name, r in res.items():
        if not r["ok"]:
            lines.append(f"| {name} | failed: {r['error']} |")
            continue
        sp = one["wall"] / r["wall"] if one and one["ok"] else float("nan")
        cpu = r.get("factor_cpu")
        lines.append(f"| {name} | {r['wall']:.2f} ({', '.join(map(str, r['walls']))}) | {sp:.2f} | {r['rss']:.0f} | "
                     f"{r['seps'] or '–'} | " + " | ".join(f"{r['events'].get(k, 0.0):.3f}" for k in ev_cols)
                     + f" | {r['nnz'] or '–'} | {[round(c, 3) for c in cpu] if cpu else '–'} |")
    lines.append("")
    for name, r in res.items():
        if r["ok"] and r.get("schur"):
            q = r["schur"]
            lines.append(f"* {name}: S in blocks of {q['blocks']} rows, {q['stored']} numbers on rank 0 (none on the "
                         f"others); the root's CPU for S: block LU {q['lu_cpu'] * 1e3:.2f} ms over the run, "
                         f"{q['sweeps']} sweeps {q['sweep_cpu'] * 1e3:.2f} ms.")
    lines.append("")
    return lines


def write_section(lines):
    path = os.path.join(HERE, "PARALLEL.md")
    text = open(path).read() if os.path.exists(path) else ""
    i = text.find(HEADING)
    head = text[:i] if i >= 0 else text.rstrip("\n") + "\n\n"
    rest = ""
    if i >= 0:
        j = text.find("\n## ", i + len(HEADING))
        rest = text[j + 1:] if j >= 0 else ""
    with open(path, "w") as f:
        f.write(head + "\n".join(lines) + "\n" + rest)


def main():
    runs = {name: [] for name, _, _ in configs()}
    for k in range(REPEAT):
        for name, root, ranks in configs():
            r = run(root, ranks)
            runs[name].append(r)
            print(f"{k} {name}: {r['wall']:.2f} s, {r['rss']:.0f} MB, seps {r['seps']}, nnz {r['nnz']}, "
                  f"cpu {r['factor_cpu']}, {r['error'] or ''}", flush=True)
    res = {name: median_of(rs) for name, rs in runs.items()}
    with open(os.path.join(HERE, "separators.json"), "w") as f:
        json.dump(dict(N=N, repeat=REPEAT, runs=runs, median=res), f, indent=1)
    lines = section(res)
    write_section(lines)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
