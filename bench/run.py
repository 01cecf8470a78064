"""`make bench`: preset costs and size scaling, written to bench/REPORT.md.

Whole-process time (interpreter and PETSc import included) is measured by running the CLI
in a subprocess; in-process time is the solve of `Simulation.solve`.  Quote ratios measured
in one run: absolute times drift on shared machines.
"""

import os
import subprocess
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

from mpdem_petsc.scenes import resolve  # noqa: E402
from mpdem_petsc.simulation import Simulation  # noqa: E402

PRESETS = ("beam", "fig4", "string", "fig8", "fig9", "fig10", "fig12", "fig12_unscaled", "fig13")
ENV = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")


def whole_process(scene, repeat=3):
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        subprocess.run([sys.executable, "-m", "mpdem_petsc", "-scene", scene, "-quiet"], check=True,
                       capture_output=True, env=ENV)
        best = min(best, time.perf_counter() - t)
    return best


def in_process(scene, repeat=5, **kw):
    best, res = np.inf, None
    for _ in range(repeat):
        sim = Simulation(resolve(scene, dict(quiet=True, **kw)))
        t = time.perf_counter()
        res = sim.solve()
        best = min(best, time.perf_counter() - t)
    its = sum(int(r.iterations.sum()) for r in res.runs)
    rel = max(r.residual[-1] for r in res.runs) / np.hypot(res.parameters["Fx"], res.parameters["Fy"])
    return best, its, rel


def main():
    lines = ["# Benchmark report (`make bench`)", "",
             f"Machine: {os.cpu_count()} cores; python {sys.version.split()[0]}. Best of several runs.", "",
             "## Presets (default load steps: 4 per stage)", "",
             "| preset | whole process [s] | in-process solve [ms] | SNES iterations | final ‖R‖/‖F_ext‖ |",
             "|---|---:|---:|---:|---:|"]
    for s in PRESETS:
        wp = whole_process(s)
        ip, its, rel = in_process(s)
        lines.append(f"| {s} | {wp:.2f} | {ip * 1e3:.1f} | {its} | {rel:.1e} |")
        print(lines[-1], flush=True)
    lines += ["", "## Size scaling (one load step per stage)", "",
              "| scene | particles | elements | unknowns | solve [s] | per particle [µs] | iterations | ‖R‖/‖F_ext‖ |",
              "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for scene in ("string", "full"):
        for N in (101, 1001, 10001, 100001):
            kw = dict(particles=N, load_steps=1)
            if scene == "full":
                kw["elements"] = (N - 1) // 4
            sim = Simulation(resolve(scene, dict(quiet=True, **kw)))
            t = time.perf_counter()
            res = sim.solve()
            dt = time.perf_counter() - t
            rr = res.runs[0]
            rel = rr.residual[-1] / np.hypot(1e4, 1e4)
            lines.append(f"| {scene} | {N} | {kw.get('elements', 0)} | {rr.problem.n} | {dt:.3f} | "
                         f"{dt / N * 1e6:.1f} | {int(rr.iterations.sum())} | {rel:.1e} |")
            print(lines[-1], flush=True)
            sim.destroy()
    with open(os.path.join(HERE, "REPORT.md"), "w") as f:
        f.write("\n".join(lines) + "\n")
    print("wrote bench/REPORT.md")


if __name__ == "__main__":
    main()
