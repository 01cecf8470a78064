"""What a checkpoint costs against a time step (issue 23; bench/REPORT.md part n).

    python bench/checkpoint.py [--sizes 1000001] [--repeats 2]

Each run is a fresh interpreter (under ``flock /tmp/big.lock`` above 2·10⁵ spheres): the string
of N spheres, preloaded, an axial packet, no frames but the first and the last (``-output_every``
10⁹), the implicit default (TSALPHA2, 6 steps, a checkpoint every 2) and the explicit velocity
Verlet (40 steps, a checkpoint every 10).  From inside the run: the wall time of each time step
(TS monitor to monitor, the checkpoint's own time taken out), and of each checkpoint
(`dynamic.checkpoint.Checkpointer`: capture, the HDF5 image in memory, the atomic write with its
fsync) with its size on disk.  Writes bench/checkpoint.json and prints the table of the report.
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile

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
    out = monitor(self, ts, k, t, X)
    stamps.setdefault(int(k), time.perf_counter())
    return out
Recorder.monitor_step = timed
from mpdem_petsc.scene.resolve import resolve
from mpdem_petsc.simulation import Simulation
kw = json.loads(sys.argv[3])
sim = Simulation(resolve("string", dict(kw, dynamics=True, quiet=True)), options_prefix="")
integ = []
from mpdem_petsc.dynamic import checkpoint
init = checkpoint.Checkpointer.__init__
def spy(self, *a, **k):
    init(self, *a, **k)
    integ.append(self)
checkpoint.Checkpointer.__init__ = spy
res = sim.solve(write=False)
ck = integ[0]
ks = sorted(stamps)
span = stamps[ks[-1]] - stamps[ks[1]]
inside = [s for k, s in zip(ck.steps, ck.seconds) if ks[1] < k <= ks[-1]]
out = dict(step=(span - sum(inside)) / max(ks[-1] - ks[1], 1), ck_seconds=ck.seconds, ck_bytes=ck.sizes,
           steps=res.runs[0].steps_taken, n=int(sim.problems[0].n), error=str(res.error)[:200] if res.error else None)
sim.destroy()
print("BENCH" + json.dumps(out))
"""

CASES = [("implicit", [], 6, 2), ("explicit", ["-ts_type", "basicsymplectic"], 40, 10)]


def child(N, petsc, steps, every, folder):
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1", PYTHONPATH=ROOT)
    kw = dict(particles=N, preload=True, Fy=0.0, load_steps=1, pulse="u", output_every=10**9,
              checkpoint_every=every, output=os.path.join(folder, "run.h5"))
    cmd = [sys.executable, "-c", CHILD, "string", json.dumps(petsc + ["-ts_max_steps", str(steps)]), json.dumps(kw)]
    if N > 200001:
        cmd = ["flock", "/tmp/big.lock"] + cmd
    p = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=ROOT)
    line = [ln for ln in p.stdout.splitlines() if ln.startswith("BENCH")]
    if not line:
        raise RuntimeError(p.stderr[-2000:])
    return json.loads(line[0][5:])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000001])
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--dir", default=None, help="folder of the checkpoint files (default: a temporary one)")
    args = ap.parse_args()
    rows = []
    for N in args.sizes:
        for name, petsc, steps, every in CASES:
            runs = []
            for _ in range(args.repeats):
                with tempfile.TemporaryDirectory(dir=args.dir) as d:
                    runs.append(child(N, petsc, steps, every, d))
            step = float(np.median([r["step"] for r in runs]))
            cks = [s for r in runs for s in r["ck_seconds"]]
            size = float(np.median([b for r in runs for b in r["ck_bytes"]]))
            rows.append(dict(N=N, n=runs[0]["n"], integrator=name, step=step, ck=float(np.median(cks)),
                             ck_all=cks, mb=size / 1e6, ratio=float(np.median(cks)) / step))
            print(json.dumps(rows[-1]), flush=True)
    with open(os.path.join(HERE, "checkpoint.json"), "w") as f:
        json.dump(rows, f, indent=1)
    print("| N | unknowns | integrator | time step [s] | checkpoint [s] (each) | size [MB] | checkpoint / step |")
    print("|---:|---:|---|---:|---|---:|---:|")
    for r in rows:
        each = ", ".join(f"{s:.2f}" for s in r["ck_all"])
        print(f"| {r['N']} | {r['n']} | {r['integrator']} | {r['step']:.3f} | {r['ck']:.2f} ({each}) | {r['mb']:.0f} "
              f"| {r['ratio']:.1f} |")


if __name__ == "__main__":
    main()
