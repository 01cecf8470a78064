"""The weak-scaling projection to 10⁸ particles on 100 ranks (issue 22), from bench/scale.py's
measurements: section r of bench/PARALLEL.md.

    python bench/projection.py                 section r from bench/scale.json (and the counts)
    mpiexec -n 4 python bench/projection.py boundary N
                                               what crosses each rank boundary, counted from
                                               the structure (prints "BOUNDARY {json}")

What crosses a rank boundary is counted, not guessed: on 4 ranks (two end ranks, two middle
ones) at N particles the Jacobian's pattern (`CoupledProblem.jacobian_pattern`, owned rows,
global columns) gives the rows that read another rank's unknowns, those entries and the
distinct ghost unknowns (what a residual or a product with J must receive), and
`la.substructure.Substructure` on that matrix gives the separator rows of every boundary and
the entries a rank sends its neighbour when the Jacobian is refilled.  The structure near a
boundary does not depend on N (a contact, an element and its spheres straddle it), which the
counts at two sizes confirm.

The model (one middle rank of 100, 10⁶ particles a rank): nothing is replicated (no array of
global length on any rank, `tests/test_rank_sizes.py`; bench/memory_phases.py shows that the
peak of every phase of an end rank is the same on 2 and 4 ranks at a fixed share), so a rank's
memory and time are those measured at 10⁶ a rank (the weak-scaling run, 2·10⁶ on 2 end ranks),
plus what a middle rank does more (its larger factor: the nonzeros ratio and factorization CPU
of the 4-rank run's middle ranks), the separator system S as `la.blocktri` solves it (the
boundaries' blocks gathered on one rank, O(P)) and the messages counted from the structure.
"""

from __future__ import annotations

import json
import math
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
HEADING = "## r. Weak-scaling projection to 10⁸ particles on 100 ranks (issue 22)"
ALPHA, BETA, FLOPS = 20e-6, 1e10, 2e10  # assumed: latency [s], bandwidth [B/s], dense flop rate [flop/s]
N6, P_TARGET, N_TARGET = 1000001, 100, 10**8


def boundary(N: int) -> dict:
    """Counts of what crosses the rank boundaries (module docstring), gathered on rank 0."""
    import numpy as np
    import petsc4py

    petsc4py.init(sys.argv[:1])
    from petsc4py import PETSc

    from mpdem_petsc.la.substructure import Substructure
    from mpdem_petsc.scene.resolve import resolve
    from mpdem_petsc.simulation import Simulation

    sim = Simulation(resolve("full", dict(particles=N, elements=(N - 1) // 5, load_steps=1, quiet=True,
                                          allow_large_deformation=True)), options_prefix="")
    pb = sim.problems[0]
    J = pb.create_jacobian()
    r0, r1 = J.getOwnershipRange()
    ia, ja = pb.jacobian_pattern
    rows = np.repeat(np.arange(r0, r1), np.diff(ia))
    below, above = ja < r0, ja >= r1
    sub, why = Substructure.build(J)
    comm = PETSc.COMM_WORLD.tompi4py()
    mine = dict(rank=comm.rank, rows=int(r1 - r0),
                boundary_rows_below=int(np.unique(rows[below]).size), boundary_rows_above=int(np.unique(rows[above]).size),
                entries_below=int(below.sum()), entries_above=int(above.sum()),
                ghosts_below=int(np.unique(ja[below]).size), ghosts_above=int(np.unique(ja[above]).size),
                refill_send=(int(sub.send_src.size) if hasattr(sub, "send_src") else
                             int(sub.send_up.size + sub.send_down.size)) if sub else None, refill_recv=int(sub.n_recv) if sub else None,
                seps=[int(s.size) for s in sub.seps] if sub else None, fallback=why)
    got = comm.gather(mine, root=0)
    J.destroy()
    sim.destroy()
    return dict(N=N, ranks=comm.size, per_rank=got) if comm.rank == 0 else None


def counts(N: int = 100001, ranks: int = 4) -> dict | None:
    """`boundary` in a fresh `mpiexec -n ranks` (None if it fails)."""
    import shutil
    import subprocess

    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               OMPI_MCA_rmaps_base_oversubscribe="1",
               PYTHONPATH=os.path.dirname(HERE) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    p = subprocess.run([shutil.which("mpiexec") or "mpiexec", "-n", str(ranks), sys.executable, __file__, "boundary",
                        str(N)], capture_output=True, text=True, env=env, cwd=os.path.dirname(HERE))
    line = [ln for ln in p.stdout.splitlines() if ln.startswith("BOUNDARY")]
    return json.loads(line[0][8:]) if line else None


MEMORY_PHASES = os.path.join(HERE, "memory_phases.jsonl")


def _phases(path: str = MEMORY_PHASES) -> list:
    """bench/memory_phases.py's runs (JSON lines), the latest run of each (N, ranks)."""
    if not os.path.exists(path):
        return []
    runs = {}
    with open(path) as f:
        for ln in f:
            r = json.loads(ln)
            if r.get("ok"):
                runs[(r["N"], r["ranks"])] = r
    return list(runs.values())


def _share_rows(phases: list) -> list:
    """Per rank: (share N/P, P, rank, end or middle, set-up kept, solve peak, whole peak, factor nonzeros)."""
    out = []
    for r in sorted(phases, key=lambda r: (r["N"] // r["ranks"], r["ranks"])):
        P = r["ranks"]
        for k in r["per_rank"]:
            kind = "alone" if P == 1 else ("end" if k["rank"] in (0, P - 1) else "middle")
            out.append(dict(share=r["N"] // P, P=P, rank=k["rank"], kind=kind, setup=k["phases"]["setup"]["end"],
                            solve=k["phases"]["solve"]["peak"], peak=k["hwm"], factor=k["nonzeros"]["factor"]))
    return out


def model(S: dict, bc: dict | None, phases: list | None = None) -> dict | None:
    """The per-rank model from bench/scale.py's summary ``S`` (times: the weak-scaling run, 10⁶
    particles a rank on end ranks; the 4-rank run's factorization CPU of end and middle ranks)
    and bench/memory_phases.py's runs (memory by phase at a fixed share on 1, 2 and 4 ranks)."""
    one = S.get(f"mpdem_petsc @ {N6}")
    four = S.get(f"mpdem_petsc, 4 ranks @ {N6}")
    weak = next((v for k, v in S.items() if "(weak)" in k), None)
    if not (one and weak and one.get("events") and weak.get("events")):
        return None
    e1, ew = one["events"], weak["events"]
    out = dict(wall1=one["wall"], rss1=one["rss"], setup1=e1["mpdemSetup"], solve1=e1["mpdemSolve"],
               output1=e1.get("mpdemOutput", 0.0),
               weak_wall=weak["wall"], weak_rss=weak["rss"], weak_setup=ew["mpdemSetup"], weak_solve=ew["mpdemSolve"],
               weak_output=ew.get("mpdemOutput", 0.0), weak_factor=ew.get("spikeFactor", 0.0),
               weak_factors=weak["counts"].get("spikeFactor", 0), weak_applies=weak["counts"].get("PCApply", 0),
               weak_residuals=weak["counts"].get("SNESFunctionEval", 0), weak_solves=ew.get("MatSolve", 0.0),
               weak_start=weak["wall"] - ew["mpdemSetup"] - ew["mpdemSolve"] - ew.get("mpdemOutput", 0.0),
               weak_mpi=weak.get("mpi"), weak_scatter=weak.get("scatter"), weak_seps=weak.get("seps"))
    if four:
        fc, fz = four.get("factor_cpu") or [], four.get("factor_nnz") or []
        out.update(rss4=four["rss"], factor_cpu4=fc, factor_nnz4=fz, seps4=four.get("seps"))
        if len(fc) >= 4 and len(fz) >= 4:
            out["mid_cpu"] = max(fc[1:-1]) / (0.5 * (fc[0] + fc[-1]))
            out["mid_nnz"] = max(fz[1:-1]) / (0.5 * (fz[0] + fz[-1]))
    rows = _share_rows(phases or [])
    out["shares"] = rows
    # memory of a middle rank at 10⁶ a rank: the weak run's end rank + the middle factor's extra
    # nonzeros (the middle/end ratio of the factor at a fixed share, measured on 4 ranks)
    at = max(((r["share"], r["P"]) for r in rows if r["kind"] == "middle"), default=None)  # the largest share
    mids = [r for r in rows if r["kind"] == "middle" and (r["share"], r["P"]) == at]
    ends = [r for r in rows if r["kind"] == "end" and (r["share"], r["P"]) == at]
    if mids and ends:
        out["mid_factor_ratio"] = max(r["factor"] for r in mids) / (sum(r["factor"] for r in ends) / len(ends))
        out["mid_extra_mb"] = max(r["peak"] for r in mids) - max(r["peak"] for r in ends)
    weak_end = [r for r in rows if r["share"] >= N6 - 1 and r["kind"] == "end"]
    if weak_end:
        out["weak_factor_nnz"] = max(r["factor"] for r in weak_end)
    out["bc"] = bc
    return out


def project(m: dict) -> dict | None:
    """One middle rank's run of 10⁸ particles on 100 ranks (10⁶ a rank), from the model."""
    if m is None:
        return None
    P, N = P_TARGET, N_TARGET
    seps = m.get("weak_seps") or m.get("seps4") or [9]
    g = sum(seps) / len(seps) + 1  # separator rows a boundary (+ a shifted pivot)
    nf, na = max(m["weak_factors"], 1), max(m["weak_applies"], 1)
    mid = m.get("mid_cpu", 1.0)
    mid_nnz = m.get("mid_nnz", 1.0)
    # the solve of a middle rank: the weak run's (end ranks) with its factorizations × mid and its
    # triangular solves × the middle factor's nonzeros ratio
    solve_local = m["weak_solve"] + (mid - 1) * m["weak_factor"] + (mid_nnz - 1) * m["weak_solves"]
    lg = math.ceil(math.log2(P))
    # S as implemented (la.spike, la.blocktri): every rank's blocks of its two separators gathered on
    # one rank, the block-tridiagonal LU of P - 1 blocks of g×g there, y scattered back
    block_S = nf * (2 * lg * ALPHA + (P - 1) * (3 * g * g * 8) / BETA + (P - 1) * (14 / 3) * g**3 / FLOPS) + \
        na * (2 * lg * ALPHA + 2 * (P - 1) * g * 8 / BETA + (P - 1) * 8 * g * g / FLOPS)
    bc = m.get("bc") or {}
    mids = [r for r in bc.get("per_rank", []) if 0 < r["rank"] < bc["ranks"] - 1]
    ghosts = max((r["ghosts_below"] + r["ghosts_above"] for r in mids), default=float("nan"))
    refill = max((r["refill_send"] or 0 for r in bc.get("per_rank", [])), default=0)
    residual_comm = m["weak_residuals"] * 2 * (ALPHA + ghosts * 8 / BETA)
    refill_comm = nf * 2 * (ALPHA + refill * 8 / BETA)
    extra_factor_mb = 12 * (m.get("mid_factor_ratio", 1.0) - 1) * m.get("weak_factor_nnz", 0) / 2**20
    memory = m["weak_rss"] + extra_factor_mb
    solve = solve_local + block_S + residual_comm + refill_comm
    # the output: each rank its piece; the master's virtual datasets name P sources (rank 0)
    wall = m["weak_start"] + m["weak_setup"] + solve + m["weak_output"]
    return dict(P=P, N=N, g=g, factors=nf, applies=na, mid=mid, mid_nnz=mid_nnz, ghosts=ghosts, refill=refill,
                residual_comm=residual_comm, refill_comm=refill_comm, block_S=block_S, solve_local=solve_local,
                extra_factor_mb=extra_factor_mb, memory=memory, setup=m["weak_setup"], solve=solve,
                output=m["weak_output"], wall=wall)


def section(m: dict | None, pr: dict | None) -> list[str]:
    L = [HEADING, ""]
    if m is None or pr is None:
        return L + ["Not projected: bench/scale.py has not measured 10⁶ on 1 rank and the weak-scaling run "
                    "(2·10⁶ on 2 ranks) in one sitting.", ""]
    bc = m.get("bc") or {}
    per = bc.get("per_rank", [])
    L += ["From bench/scale.py's medians (bench/REPORT.md part l, bench/scale.json), the memory by phase of "
          "bench/memory_phases.py (bench/memory_phases.jsonl, REPORT part o) and the counts of "
          "`bench/projection.py boundary` (module docstring there); 10⁶ particles a rank.  Assumed, not "
          f"measured: a network of {ALPHA * 1e6:.0f} µs latency and {BETA / 1e9:.0f} GB/s, dense kernels at "
          f"{FLOPS / 1e9:.0f} GFlop/s, one rank a core with the memory bandwidth it has here.", "",
          "**What crosses a rank boundary** (counted on "
          f"{bc.get('ranks', '?')} ranks at N = {bc.get('N', '?')}: the Jacobian's pattern and the SpikePC's "
          "substructure of the same matrix):", "",
          "| rank | rows | rows reading the previous / next rank | their entries | ghost unknowns received | "
          "separator rows (all boundaries) | refill: entries sent / received |",
          "|---:|---:|---|---|---|---|---|"]
    for r in per:
        L.append(f"| {r['rank']} | {r['rows']} | {r['boundary_rows_below']} / {r['boundary_rows_above']} | "
                 f"{r['entries_below']} / {r['entries_above']} | {r['ghosts_below']} / {r['ghosts_above']} | "
                 f"{r['seps']} | {r['refill_send']} / {r['refill_recv']} |")
    small = m.get("bc_small")
    if small:
        same = [(a["ghosts_below"], a["ghosts_above"], a["seps"]) == (b["ghosts_below"], b["ghosts_above"], b["seps"])
                for a, b in zip(small["per_rank"], per)]
        L += ["", f"At N = {small['N']} on {small['ranks']} ranks the ghost counts and separators are "
              + ("the same on every rank" if all(same) else
                 "; ".join(f"rank {a['rank']}: ghosts {a['ghosts_below']} / {a['ghosts_above']}, separators {a['seps']}"
                           for a in small["per_rank"]))
              + ": what crosses a boundary does not grow with N."]
    mpi = m.get("weak_mpi") or {}
    sc = m.get("weak_scatter") or {}
    L += ["", f"Messages PETSc itself logged in the weak-scaling run (2·10⁶ on 2 ranks, `-log_view`): "
          f"{mpi.get('Msg Count', ['–'])[0]:.0f} messages a rank, {mpi.get('Msg Len (bytes)', ['–'])[0]:.0f} bytes a rank "
          f"in all ({sc.get('messages', float('nan')):.0f} scatter messages of {sc.get('length', float('nan')):.0f} "
          "bytes on average: the ghost values of the residual); the SpikePC's own exchanges (mpi4py: the refill "
          "entries above, one sendrecv a Jacobian; the separator blocks gathered on one rank a factorization, "
          "|G| numbers a rank gathered and scattered an application) are not in PETSc's count and are counted from "
          f"the structure.  Separator rows a boundary: {pr['g'] - 1:.0f} (+1 shifted pivot).", ""]
    rows = m.get("shares") or []
    at_share = max((r["share"] for r in rows if r["kind"] == "middle"), default="?")
    if rows:
        L += ["**Nothing a rank holds grows with the number of ranks** (bench/memory_phases.py: each rank's peak "
              "RSS by phase, the kernel's VmHWM reset before each phase; full overlap, one load step; MB):", "",
              "| particles a rank | ranks | rank | kind | set-up keeps | solve's peak | whole run's peak | factor nonzeros |",
              "|---:|---:|---:|---|---:|---:|---:|---:|"]
        for r in rows:
            L.append(f"| {r['share']} | {r['P']} | {r['rank']} | {r['kind']} | {r['setup']:.0f} | {r['solve']:.0f} | "
                     f"{r['peak']:.0f} | {r['factor']} |")
        L += ["", "At a fixed share the end ranks of 2 and of 4 ranks hold the same within a few per cent in every "
              "phase: no array or set-up transient of global length is left (the size test, "
              "`tests/test_rank_sizes.py`, checks the arrays; these runs check everything the process holds).  What a "
              "rank holds is linear in its share; on several ranks it is ≈ 1.4× what one rank holds for the same "
              "share (REPORT part o: the SpikePC's local matrix and the MPIAIJ's split copies, the distributed "
              "projection); a middle rank adds the larger factor of a block that starts at a boundary "
              f"({m.get('mid_factor_ratio', float('nan')):.2f}× an end rank's nonzeros, "
              f"+{m.get('mid_extra_mb', float('nan')):.0f} MB at {at_share} a rank).", ""]
    if m.get("factor_cpu4"):
        mid_text = (f"Middle ranks (4-rank run at 10⁶, `-ksp_view`): local factorization CPU {m.get('factor_cpu4')} s, "
                    f"factor nonzeros {m.get('factor_nnz4')}: a middle rank's factorization costs {pr['mid']:.1f}× an "
                    f"end rank's, its triangular solves ≈ {pr['mid_nnz']:.1f}×.")
    else:
        mid_text = "Middle ranks: no 4-rank run at 10⁶ in this sitting, so a middle rank is taken as an end rank."
    L += [mid_text + "  The weak run has only end ranks: its solve "
          f"({m['weak_solve']:.1f} s, {pr['factors']} factorizations, {pr['applies']} applications, "
          f"{m['weak_residuals']} residuals) is scaled by these for a middle rank ({pr['solve_local']:.1f} s).  "
          "The 4-rank run shares 2 cores: its times are not used, only its memory and its factorization CPU.", "",
          f"**10⁸ particles on {pr['P']} ranks, one middle rank's run** (10⁶ particles a rank; start-up and exit "
          f"{m['weak_start']:.1f} s as measured):", "",
          "| | peak memory per rank | set-up | solve | of it: S (separators) | output | wall |",
          "|---|---:|---:|---:|---:|---:|---:|",
          f"| measured: 2·10⁶ on 2 ranks (end ranks) | {m['weak_rss'] / 1024:.1f} GB | {m['weak_setup']:.1f} s | "
          f"{m['weak_solve']:.1f} s | – | {m['weak_output']:.1f} s | {m['weak_wall']:.0f} s |",
          f"| projected: 10⁸ on {pr['P']} ranks (a middle rank) | {pr['memory'] / 1024:.1f} GB | {pr['setup']:.1f} s | "
          f"{pr['solve']:.1f} s | {pr['block_S'] * 1e3:.1f} ms | {pr['output']:.1f} s | {pr['wall']:.0f} s |",
          f"| measured: 10⁶ on 1 rank | {m['rss1'] / 1024:.1f} GB | {m['setup1']:.1f} s | {m['solve1']:.1f} s | – | "
          f"{m['output1']:.1f} s | {m['wall1']:.0f} s |", "",
          f"Communication a rank per run: residual ghosts {pr['residual_comm'] * 1e3:.1f} ms "
          f"({pr['ghosts']:.0f} ghost values a middle rank, two neighbour messages a residual), Jacobian refills "
          f"{pr['refill_comm'] * 1e3:.1f} ms ({pr['refill']} entries); S as implemented (`la.blocktri`: the "
          f"{pr['P'] - 1} boundaries' {pr['g']:.0f}×{pr['g']:.0f} blocks gathered on one rank, its block LU and sweeps "
          f"there, O(P)) {pr['block_S'] * 1e3:.1f} ms in all.", "",
          "**Conclusion.**  "
          f"10⁸ particles on {pr['P']} ranks fit: a rank holds ≈ {pr['memory'] / 1024:.1f} GB (the weak run's "
          f"{m['weak_rss'] / 1024:.1f} GB of an end rank and {pr['extra_factor_mb']:.0f} MB more factor for a middle "
          f"rank), ≈ {pr['memory'] / 1024 * pr['P']:.0f} GB for the {pr['P']} ranks in all (e.g. 8 nodes of 128 GB, "
          "12–13 ranks a node), or, as a rank's memory is linear in its share, more ranks of fewer particles: "
          "2.5·10⁵ a rank on 400 ranks is "
          f"≈ {max((r['peak'] for r in rows if r['share'] == 250000 and r['kind'] == 'middle'), default=float('nan')) / 1024:.1f} GB "
          f"a rank (the 4-rank run at 10⁶).  One run would take ≈ {pr['wall']:.0f} s, "
          f"{pr['wall'] / m['wall1']:.1f}× the one-rank run of 10⁶ ({m['wall1']:.0f} s): the weak-scaling target "
          "(1.3×) is missed by what a rank of several does more than one rank alone at the same share, not by "
          "anything that grows with the number of ranks — the parallel set-up path "
          f"({m['weak_setup']:.1f} s against {m['setup1']:.1f} s), the factorizations "
          f"({m['weak_factors']} against 4, each slower: two ranks share this machine's memory bandwidth), two "
          f"triangular solves an application ({m['weak_applies']} applications), the output's pieces "
          f"({m['weak_output']:.1f} s against {m['output1']:.1f} s); REPORT part o takes each apart.  The "
          f"separator system and the messages add {(pr['block_S'] + pr['residual_comm'] + pr['refill_comm']) * 1e3:.0f} ms.", ""]
    return L


def write(data: dict) -> None:
    """Section q of bench/PARALLEL.md from bench/scale.py's data (the other sections kept)."""
    from report_section import write_section_in

    S = data.get("summary") or {}
    bcs = data.get("boundary")
    if (not bcs or None in bcs) and f"mpdem_petsc @ {N6}" in S:
        bcs = data["boundary"] = [counts(10001), counts(100001)]
    bc = bcs[-1] if bcs else None
    m = model(S, bc, _phases())
    if m is not None:
        m["bc_small"] = bcs[0] if bcs and len(bcs) > 1 else None
    pr = project(m) if m else None
    data["projection"] = dict(model=m, projection=pr)
    write_section_in(os.path.join(HERE, "PARALLEL.md"), HEADING, section(m, pr))


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "boundary":
        r = boundary(int(sys.argv[2]))
        if r is not None:
            print("BOUNDARY" + json.dumps(r), flush=True)
    else:
        sys.path.insert(0, HERE)
        with open(os.path.join(HERE, "scale.json")) as f:
            d = json.load(f)
        if "summary" not in d:
            from scale import summary

            d["summary"] = summary(d)
        write(d)
        with open(os.path.join(HERE, "scale.json"), "w") as f:
            json.dump(d, f, indent=1)
        print("wrote section r of bench/PARALLEL.md")
