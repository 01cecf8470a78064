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

The model (all per rank, 10⁶ particles a rank): memory m(P, N) = m₀ + a·N + b·N/P and set-up
time s(P, N) = s_a·N + s_b·N/P, fitted to the 1- and 2-rank runs at 10⁶ (a, s_a: what every
rank holds or does for the whole problem; b, s_b: its share), checked against the 4-rank run
(memory) and the weak-scaling run (2·10⁶ on 2 ranks: memory and set-up); the solve of a rank
is the weak run's (10⁶ a rank) with a middle rank's factorizations × the measured middle/end
ratio (4-rank run), plus the separator system S of all boundaries and the messages.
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


def _fit(y1, y2, N=N6, P1=1, P2=2):
    """(replicated per particle, distributed per particle) from y at P1 and P2 ranks, both at N:
    y = a·N + b·N/P."""
    b = (y1 - y2) / N / (1.0 / P1 - 1.0 / P2)
    b = min(max(b, 0.0), y1 / N * P1)  # (clamped: a noisy pair cannot make either < 0)
    return (y1 / N - b / P1), b


def model(S: dict, bc: dict | None) -> dict | None:
    """The projection's numbers from bench/scale.py's summary ``S`` and the boundary counts."""
    one, two = S.get(f"mpdem_petsc @ {N6}"), S.get(f"mpdem_petsc, 2 ranks @ {N6}")
    four = S.get(f"mpdem_petsc, 4 ranks @ {N6}")
    weak = next((v for k, v in S.items() if "(weak)" in k), None)
    small = S.get("mpdem_petsc @ 10001")
    if not (one and two and one.get("events") and two.get("events")):
        return None
    m0 = small["rss"] if small else 0.0
    # memory: fitted to the two largest rank counts (what P = 100 extrapolates from), checked
    # on the others
    if four:
        a, b = _fit(two["rss"] - m0, four["rss"] - m0, P1=2, P2=4)
        mem_fit = "2 and 4 ranks"
    else:
        a, b = _fit(one["rss"] - m0, two["rss"] - m0)
        mem_fit = "1 and 2 ranks"
    e1, e2 = one["events"], two["events"]
    sa, sb = _fit(e1["mpdemSetup"], e2["mpdemSetup"])
    oa, ob = _fit(e1.get("mpdemOutput", 0.0), e2.get("mpdemOutput", 0.0))
    a12, b12 = _fit(one["rss"] - m0, two["rss"] - m0)
    out = dict(m0=m0, a=a, b=b, a12=a12, b12=b12, mem_fit=mem_fit, rss1_model=m0 + a * N6 + b * N6, sa=sa, sb=sb, oa=oa, ob=ob, rss1=one["rss"], rss2=two["rss"], setup1=e1["mpdemSetup"],
               setup2=e2["mpdemSetup"], wall1=one["wall"], wall2=two["wall"],
               solve1=e1["mpdemSolve"])
    if four:
        out.update(rss4=four["rss"], rss4_model=m0 + a * N6 + b * N6 / 4, factor_cpu4=four.get("factor_cpu"),
                   factor_nnz4=four.get("factor_nnz"), seps4=four.get("seps"))
        fc = four.get("factor_cpu") or []
        fz = four.get("factor_nnz") or []
        if len(fc) >= 4 and len(fz) >= 4:
            out["mid_cpu"] = max(fc[1:-1]) / (0.5 * (fc[0] + fc[-1]))
            out["mid_nnz"] = max(fz[1:-1]) / (0.5 * (fz[0] + fz[-1]))
    if weak and weak.get("events"):
        ew = weak["events"]
        Nw = 2 * N6 - 1
        out.update(weak_wall=weak["wall"], weak_rss=weak["rss"], weak_rss_model=m0 + a * Nw + b * Nw / 2,
                   weak_setup=ew["mpdemSetup"], weak_setup_model=sa * Nw + sb * Nw / 2, weak_solve=ew["mpdemSolve"],
                   weak_output=ew.get("mpdemOutput", 0.0), weak_factor=ew.get("spikeFactor", 0.0),
                   weak_factors=weak["counts"].get("spikeFactor", 0), weak_applies=weak["counts"].get("PCApply", 0),
                   weak_residuals=weak["counts"].get("SNESFunctionEval", 0), weak_solves=ew.get("MatSolve", 0.0),
                   weak_start=weak["wall"] - ew["mpdemSetup"] - ew["mpdemSolve"] - ew.get("mpdemOutput", 0.0),
                   weak_mpi=weak.get("mpi"), weak_scatter=weak.get("scatter"), weak_seps=weak.get("seps"))
    out["bc"] = bc
    return out


def project(m: dict) -> dict | None:
    """Per-rank time and memory of one run at 10⁸ on 100 ranks, today and with the walls removed."""
    if "weak_wall" not in m:
        return None
    P, N, n = P_TARGET, N_TARGET, N_TARGET / P_TARGET
    seps = m.get("weak_seps") or m.get("seps4") or [23]
    g = sum(seps) / len(seps) + 1  # separator rows a boundary (+ a shifted pivot)
    nS = (P - 1) * g
    nf, na = max(m["weak_factors"], 1), max(m["weak_applies"], 1)
    mid = m.get("mid_cpu", 1.0)
    mid_nnz = m.get("mid_nnz", 1.0)
    # the solve of a middle rank: the weak run's (end ranks) with its factorizations × mid and
    # its triangular solves × the middle factor's nonzeros ratio
    solve_local = m["weak_solve"] + (mid - 1) * m["weak_factor"] + (mid_nnz - 1) * m["weak_solves"]
    lg = math.ceil(math.log2(P))
    dense_S = nf * ((2 / 3) * nS**3 / FLOPS + 2 * lg * ALPHA + 2 * nS * nS * 8 / BETA) + \
        na * (nS * nS * 2 / FLOPS + 2 * lg * ALPHA + 2 * nS * 8 / BETA)
    bc = m.get("bc") or {}
    # with the walls removed: the separators of the counted tree (minimum separators once merged)
    bseps = [x for r in bc.get("per_rank", [])[:1] for x in (r["seps"] or [])]
    gf = (sum(bseps) / len(bseps) + 1) if bseps else g
    block_S = nf * lg * (2 * (8 / 3) * gf**3 / FLOPS + ALPHA + gf * gf * 8 / BETA) + \
        na * 2 * lg * (2 * gf * gf / FLOPS + ALPHA + gf * 8 / BETA)
    mids = [r for r in bc.get("per_rank", []) if 0 < r["rank"] < bc["ranks"] - 1]
    ghosts = max((r["ghosts_below"] + r["ghosts_above"] for r in mids), default=float("nan"))
    refill = max((r["refill_send"] or 0 for r in bc.get("per_rank", [])), default=0)
    residual_comm = m["weak_residuals"] * 2 * (ALPHA + ghosts * 8 / BETA)
    refill_comm = nf * 2 * (ALPHA + refill * 8 / BETA)
    # the set-up's growth with the total N at a fixed share per rank, measured: the weak run
    # (2·10⁶ on 2 ranks) against 10⁶ on 2 ranks; the linear fit of 1 → 2 ranks where larger
    grow = max(m["sa"], (m["weak_setup"] - m["setup2"]) / N6 - m["sb"] / 2)
    m["setup_growth"] = grow
    today = dict(
        memory=m["m0"] + m["a"] * N + m["b"] * n + nS * nS * 8 / 2**20,
        setup=grow * N + m["sb"] * n, output=m["oa"] * N + m["ob"] * n, solve=solve_local + dense_S + residual_comm +
        refill_comm, S=dense_S)
    fixed = dict(memory=m["m0"] + m["b"] * n, setup=m["sb"] * n, output=m["ob"] * n,
                 solve=solve_local - (mid - 1) * m["weak_factor"] - (mid_nnz - 1) * m["weak_solves"] + block_S +
                 residual_comm + refill_comm, S=block_S)
    for d in (today, fixed):
        d["wall"] = m["weak_start"] + d["setup"] + d["solve"] + d["output"]
    return dict(P=P, N=N, g=g, gf=gf, nS=nS, factors=nf, applies=na, mid=mid, mid_nnz=mid_nnz, ghosts=ghosts, refill=refill,
                residual_comm=residual_comm, refill_comm=refill_comm, dense_S=dense_S, block_S=block_S,
                today=today, fixed=fixed, solve_local=solve_local)


def section(m: dict | None, pr: dict | None) -> list[str]:
    L = [HEADING, ""]
    if m is None or pr is None:
        return L + ["Not projected: bench/scale.py has not measured 10⁶ on 1 and 2 ranks, 4 ranks and the "
                    "weak-scaling run (2·10⁶ on 2 ranks) in one sitting.", ""]
    bc = m.get("bc") or {}
    per = bc.get("per_rank", [])
    L += ["From bench/scale.py's medians (bench/REPORT.md part l, bench/scale.json) and the counts of "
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
          "entries above, one sendrecv a Jacobian; S summed by an allreduce of |S|² doubles a factorization and "
          "of |S| doubles an application) are not in PETSc's count and are counted from the structure.  "
          f"Separator rows a boundary: {pr['g'] - 1:.0f} (+1 shifted pivot) → |S| = {pr['nS']:.0f} at "
          f"{pr['P']} ranks.", "",
          "**Per-rank model, fitted and checked** (m₀ = the 10⁴ run's peak, "
          f"{m['m0']:.0f} MB, for the interpreter and libraries; memory fitted to the runs on {m['mem_fit']} at 10⁶, "
          "set-up and output to 1 and 2 ranks):", "",
          "| quantity | replicated (every rank, ∝ total N) | distributed (∝ N/P) | check: model / measured |",
          "|---|---:|---:|---|"]
    chk = []
    if "rss4" in m and m["mem_fit"] != "2 and 4 ranks":
        chk.append(f"4 ranks at 10⁶: {m['rss4_model']:.0f} / {m['rss4']:.0f} MB")
    else:
        chk.append(f"1 rank at 10⁶: {m['rss1_model']:.0f} / {m['rss1']:.0f} MB")
    chk.append(f"2·10⁶ on 2 ranks: {m['weak_rss_model']:.0f} / {m['weak_rss']:.0f} MB")
    L.append(f"| peak memory [MB per 10⁶ particles] | {m['a'] * N6:.0f} | {m['b'] * N6:.0f} | {'; '.join(chk)} |")
    L.append(f"| set-up `mpdemSetup` [s per 10⁶] | {m['sa'] * N6:.2f} | {m['sb'] * N6:.2f} | 2·10⁶ on 2 ranks: "
             f"{m['weak_setup_model']:.2f} / {m['weak_setup']:.2f} s |")
    L.append(f"| output `mpdemOutput` [s per 10⁶] | {m['oa'] * N6:.2f} | {m['ob'] * N6:.2f} | |")
    if m["setup_growth"] > m["sa"] * 1.2:
        L += ["", f"The set-up fails the check: at a fixed share per rank (10⁶ on 2 ranks {m['setup2']:.1f} s, 2·10⁶ "
              f"on 2 ranks {m['weak_setup']:.1f} s) it grows by {m['setup_growth'] * N6:.1f} s per 10⁶ of the total "
              "N, more than the 1 → 2-rank fit says: the projection uses that measured growth for today's set-up "
              "(whether contention on the shared machine inflated the weak run shows in its repetitions, part l)."]
    if m["mem_fit"] == "2 and 4 ranks":
        L += ["", f"The peak is not linear in 1/P (its phase changes with P): fitted to 1 and 2 ranks instead, the "
              f"replicated part is {m['a12'] * N6:.0f} MB and the distributed part {m['b12'] * N6:.0f} MB per 10⁶, so at "
              f"10⁸ on {P_TARGET} ranks a rank would hold {(m['m0'] + m['a12'] * N_TARGET + m['b12'] * N_TARGET / P_TARGET) / 1024:.0f} GB "
              f"today and {(m['m0'] + m['b12'] * N_TARGET / P_TARGET) / 1024:.1f} GB with the walls removed: the two fits "
              "bracket the projection below."]
    t, f = pr["today"], pr["fixed"]
    if m.get("factor_cpu4"):
        mid_text = (f"Middle ranks (4-rank run at 10⁶, `-ksp_view`): local factorization CPU {m.get('factor_cpu4')} s, "
                    f"factor nonzeros {m.get('factor_nnz4')}: a middle rank's factorization costs {pr['mid']:.1f}× an "
                    f"end rank's, its triangular solves ≈ {pr['mid_nnz']:.1f}×.")
    else:
        mid_text = ("Middle ranks: no 4-rank run at 10⁶ in this sitting, so a middle rank is taken as an end rank "
                    "(an underestimate: bench part p measured 3.4× for its factorizations at 10⁵).")
    L += ["", mid_text + "  The weak run has only end ranks: its solve "
          f"({m['weak_solve']:.1f} s, {pr['factors']} factorizations, {pr['applies']} applications, "
          f"{m['weak_residuals']} residuals) is scaled by these for a middle rank ({pr['solve_local']:.1f} s).  "
          "The 4-rank run shares 2 cores: its times are not used, only its memory and its factorization CPU.", "",
          f"**10⁸ particles on {pr['P']} ranks, one rank's run** (start-up and exit {m['weak_start']:.1f} s as measured):",
          "", "| | peak memory per rank | set-up | solve | of it: S (separators) | output | wall |",
          "|---|---:|---:|---:|---:|---:|---:|"]
    for name, d in (("today's code (projected)", t), ("walls removed (assumptions below)", f)):
        L.append(f"| {name} | {d['memory'] / 1024:.1f} GB | {d['setup']:.1f} s | {d['solve']:.1f} s | {d['S']:.2f} s | "
                 f"{d['output']:.1f} s | {d['wall']:.0f} s |")
    L += ["", f"Communication a rank per run (both rows): residual ghosts {pr['residual_comm'] * 1e3:.1f} ms "
          f"({pr['ghosts']:.0f} ghost values a middle rank, two neighbour messages a residual), Jacobian refills "
          f"{pr['refill_comm'] * 1e3:.1f} ms ({pr['refill']} entries); S: dense and redundant as implemented "
          f"{pr['dense_S']:.2f} s (its (2/3)|S|³ flops on every rank and an allreduce of {pr['nS'] ** 2 * 8 / 1e6:.0f} MB a "
          f"factorization), by block cyclic reduction of its block-tridiagonal structure {pr['block_S'] * 1e3:.1f} ms "
          f"(⌈log₂ P⌉ = {math.ceil(math.log2(pr['P']))} neighbour steps of {pr['gf']:.0f}×{pr['gf']:.0f} blocks: the "
          "separators of the counted tree).  The timed runs used the separators their `-ksp_view` shows "
          f"({pr['g'] - 1:.0f} rows); the counts above are of the tree this section was written from "
          "(`bench/projection.py boundary`), which may be newer.", "",
          "**Conclusion.**  "
          f"Today 10⁸ particles cannot run on any number of nodes: every rank holds the replicated part, "
          f"{m['a'] * N6:.0f} MB per 10⁶ particles of the whole problem (the fit's replicated part; by the README's "
          f"analysis the global arrays of the layout, the storage order and the contact map built on every rank), so {t['memory'] / 1024:.0f} GB a rank whatever the number of "
          f"ranks, and every rank repeats the replicated set-up, {m['setup_growth'] * N6:.1f} s per 10⁶ of the whole problem, "
          f"≈ {t['setup'] / 60:.0f} min; the output gathers the whole answer on one rank ({t['output']:.0f} s).  The "
          "solve itself is not the wall: per rank it stays that of 10⁶ with the middle ranks' larger factors, and "
          f"the dense redundant S costs {t['S']:.1f} s.  With the walls removed — "
          "(1) no array of global length on any rank and the set-up built by each rank for its own rows (only the "
          "distributed parts b and s_b above remain), (2) output written per rank, (3) S solved by block cyclic "
          "reduction and (4) middle ranks no dearer than end ranks (minimum separators, issue 22 item 3) — one rank "
          f"would hold {f['memory'] / 1024:.1f} GB and the run take ≈ {f['wall']:.0f} s (set-up {f['setup']:.1f} s, solve "
          f"{f['solve']:.1f} s of which {f['S'] * 1e3:.0f} ms for S and {(pr['residual_comm'] + pr['refill_comm']) * 1e3:.1f} ms "
          f"of messages): {f['wall'] / m['wall1']:.1f}× the 10⁶ one-rank run ({m['wall1']:.0f} s), against "
          f"{m['weak_wall']:.0f} s measured today for 10⁶ a rank on 2 ranks.  The time per rank stops growing with the "
          "total N once the set-up is distributed, but that alone does not reach the 1.3× weak-scaling target: the "
          f"weak run's solve of 10⁶ a rank ({m['weak_solve']:.1f} s) is {m['weak_solve'] / m['solve1']:.1f}× the "
          f"one-rank solve of 10⁶ ({m['solve1']:.1f} s) — more Newton work at 2·10⁶ and two ranks sharing this "
          "machine's memory bandwidth.  What the projection assumes fixed is "
          "exactly (1)–(4); everything else is measured at 10⁶ a rank on this 2-core machine (two ranks share its "
          "memory bandwidth, a node's cores would too).", ""]
    return L


def write(data: dict) -> None:
    """Section q of bench/PARALLEL.md from bench/scale.py's data (the other sections kept)."""
    from report_section import write_section_in

    S = data.get("summary") or {}
    bcs = data.get("boundary")
    if (not bcs or None in bcs) and f"mpdem_petsc @ {N6}" in S:
        bcs = data["boundary"] = [counts(10001), counts(100001)]
    bc = bcs[-1] if bcs else None
    m = model(S, bc)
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
