"""Part k of `make bench-dynamics` (bench/DYNAMICS.md): what one time step costs, before and after
issue 22's item 4, from inside the run.

Each run is a fresh interpreter (`/usr/bin/time -v` for the peak RSS; /tmp/big.lock above
2·10⁵ spheres).  The per-step cost is taken from the TS monitor: the wall time from the monitor
of step 1 to that of the last step over the steps in between, so it holds every step's share of
the work done every few steps (the energy guard every 10) and none of the frames stored at the
first and last step (the preload, the set-up and the stable-step search are outside it too).
Runs: the string and the full overlap (``-elements N/5``), preloaded, an axial packet, no frames
but the first and last (``output_every`` 10⁹); explicit velocity Verlet at its default step and
the implicit default (TSALPHA2, ρ∞ = 1, Newton with LU).

``BENCH_BEFORE=<tree>`` runs each case with that source tree too (PYTHONPATH; e.g. a worktree of
the commit before the change), alternating with this one, so that the two columns come from one
sitting.  ``BENCH_REPEAT`` (default 3) runs of each; the medians are reported.  BENCH_MAX_N caps N.
"""

import json
import os
import subprocess
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)

CHILD = r"""
import json, sys, time
import petsc4py; petsc4py.init(sys.argv[:1] + json.loads(sys.argv[2]))
from mpdem_petsc.dynamic.recorder import Recorder
stamps = {}
monitor = Recorder.monitor_step
def timed(self, ts, k, t, X):
    stamps.setdefault(int(k), (time.perf_counter(), time.process_time()))
    return monitor(self, ts, k, t, X)
Recorder.monitor_step = timed
from mpdem_petsc.scene.resolve import resolve
from mpdem_petsc.simulation import Simulation
scene, kw = sys.argv[1], json.loads(sys.argv[3])
sim = Simulation(resolve(scene, dict(kw, dynamics=True, quiet=True)), options_prefix="")
res = sim.solve(write=False)
rr = res.runs[0]
ks = sorted(stamps)
k1, kn = ks[1], ks[-1]
out = dict(per_step=(stamps[kn][0] - stamps[k1][0]) / max(kn - k1, 1),
           cpu_step=(stamps[kn][1] - stamps[k1][1]) / max(kn - k1, 1), steps=rr.steps_taken, dt=rr.dt, n=int(sim.problems[0].n),
           its=int(rr.iterations[-1]), error=str(res.error)[:200] if res.error else None)
sim.destroy()
print("BENCH" + json.dumps(out))
"""


def child(tree, scene, kw, petsc):
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1", PYTHONPATH=tree)
    cmd = ["/usr/bin/time", "-v", sys.executable, "-c", CHILD, scene, json.dumps(list(petsc)), json.dumps(kw)]
    if kw.get("particles", 0) > 200001:
        cmd = ["flock", "/tmp/big.lock"] + cmd
    p = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=tree)
    line = [ln for ln in p.stdout.splitlines() if ln.startswith("BENCH")]
    if not line:
        return dict(error=(p.stderr.strip().splitlines() or ["?"])[-1][:160])
    out = json.loads(line[0][5:])
    for ln in p.stderr.splitlines():
        if "Maximum resident set size" in ln:
            out["rss_mb"] = int(ln.split(":")[1]) / 1024.0
    return out


def _median(runs, key):
    vals = [r[key] for r in runs if key in r and not r.get("error")]
    return float(np.median(vals)) if vals else float("nan")


def part_k(lines, max_n):
    before = os.environ.get("BENCH_BEFORE")
    repeat = int(os.environ.get("BENCH_REPEAT", "3"))
    trees = [("after", ROOT)] + ([("before", os.path.abspath(before))] if before else [])
    head = "| scene | particles | unknowns | integrator | steps | Newton its/step |"
    rule = "|---|---:|---:|---|---:|---:|"
    for name, _ in trees:
        head += f" per step, {name}: wall / CPU [ms] |"
        rule += "---:|"
    if before:
        head += " before/after (wall, CPU) |"
        rule += "---:|"
    head += " peak RSS after [MB] |"
    rule += "---:|"
    lines += ["## k. Dynamics: the cost of one time step (issue 22, item 4)", "",
              "From the TS monitor: the wall time from step 1 to the last step over the steps between "
              "(each step's share of the energy guard every 10 steps included; the first and last frames, "
              f"the preload, the set-up and the stable-step search not), wall and CPU (process) time (on a shared "
              f"machine the CPU time is the steadier).  Medians of {repeat} runs"
              + (", the two trees alternating in one sitting" if before else "") + ".  The string, and the "
              "full overlap with -elements N/5; preloaded, an axial packet.  Explicit: velocity Verlet at "
              "0.9 of its stable step.  Implicit: the default TSALPHA2 (ρ∞ = 1), Newton with LU.", "",
              head, rule]
    for N in (10001, 100001, 1000001):
        if N > max_n:
            continue
        for scene in ("string", "full"):
            for integ, petsc in (("explicit", ["-ts_type", "basicsymplectic", "-ts_max_steps", "40"]),
                                 ("implicit", ["-ts_max_steps", "6" if N < 1000001 else "5"])):
                kw = dict(particles=N, preload=True, Fy=0.0, load_steps=1, pulse="u", output_every=10**9)
                if scene == "full":
                    kw["elements"] = N // 5
                runs = {name: [] for name, _ in trees}
                for _ in range(repeat if N < 1000001 else int(os.environ.get("BENCH_REPEAT_BIG", repeat))):
                    for name, tree in trees:
                        runs[name].append(child(tree, scene, kw, petsc))
                        print(scene, N, integ, name, runs[name][-1], flush=True)
                a = runs["after"]
                ok = [r for r in a if not r.get("error")]
                if not ok:
                    lines.append(f"| {scene} | {N} | – | {integ} | – | – | failed: {a[0]['error'][:80]} |")
                    continue
                r0 = ok[0]
                row = f"| {scene} | {N} | {r0['n']} | {integ} | {r0['steps']} | {r0['its'] / max(r0['steps'], 1):.2f} |"
                meds = {name: (_median(runs[name], "per_step"), _median(runs[name], "cpu_step")) for name, _ in trees}
                for name, _ in trees:
                    row += f" {meds[name][0] * 1e3:.1f} / {meds[name][1] * 1e3:.1f} |"
                if before:
                    row += f" {meds['before'][0] / meds['after'][0]:.2f}, {meds['before'][1] / meds['after'][1]:.2f} |"
                row += f" {_median(a, 'rss_mb'):.0f} |"
                lines.append(row)
                print(row, flush=True)
    lines.append("")


if __name__ == "__main__":
    out = []
    part_k(out, int(os.environ.get("BENCH_MAX_N", "1000001")))
    print("\n".join(out))
    with open(os.path.join(HERE, "dynamics_step.json"), "w") as f:
        json.dump(dict(generated=time.strftime("%Y-%m-%d %H:%M"), lines=out), f, indent=1)
