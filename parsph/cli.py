"""Command line: parsph run | restart | status | info | diff."""
from __future__ import annotations

import argparse
import math
import sys

from . import __version__
from .config import load_case
from .derivation import derive
from .schema import CaseError


#: exit codes: a mistake in the input or the output directory; a physics stop (lost
#: particles, a collapsed time step); an output file that could not be written
EXIT_USAGE, EXIT_PHYSICS, EXIT_WRITE = 2, 3, 4


def _parser():
    ap = argparse.ArgumentParser(prog="parsph", description="MPI-parallel weakly-compressible "
                                 "SPH for long-duration sloshing (δR-SPH and enhancements).")
    ap.add_argument("--version", action="version", version=f"parsph {__version__}")
    sub = ap.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="run a case")
    r.add_argument("case", help="case file (TOML)")
    r.add_argument("-o", "--out", required=True, help="output directory")
    r.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a case-file key (repeatable)")
    r.add_argument("--t-end", type=float, help="simulated end time [s] (overrides time.t_end)")
    r.add_argument("--overwrite", action="store_true", help="replace the run that the output "
                   "directory holds (the files parsph wrote there are deleted first; a "
                   "directory that also holds files parsph did not write is refused); "
                   "without it, a directory that holds a run is refused")
    rs = sub.add_parser("restart", help="continue a run from its newest intact checkpoint "
                        "(any rank count)")
    rs.add_argument("out", help="output directory of the run")
    rs.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                    help="change a key that may change on restart: time.t_end, "
                    "time.max_steps, time.wall_budget, output.*, checkpoint.*, parallel.* "
                    "(repeatable)")
    rs.add_argument("--t-end", type=float, help="new simulated end time [s]")
    rs.add_argument("--accept-changed-inputs", action="store_true", help="continue even "
                    "though an input file (a motion table) changed since the run read it "
                    "(its checksum is recorded; without this flag such a restart is "
                    "refused); the log records it")
    rs.add_argument("--new-timeseries", action="store_true", help="start a new "
                    "timeseries.h5 from the checkpoint on (the old one is kept beside it as "
                    "timeseries.h5.before-step-N): for a time series too damaged to continue")
    st = sub.add_parser("status", help="how far a run got, from its lock, its newest "
                        "intact checkpoint (checksums verified), its final state and its "
                        "log; exit 0 finished, 1 can be continued with `parsph restart`, 2 "
                        "nothing to continue (no such directory, not a run, no intact "
                        "checkpoint), 3 failed (physics stop), 4 running now, 5 stopped at "
                        "time.max_steps before t_end")
    st.add_argument("out")
    st.add_argument("--pieces", action="store_true", help="also list the pieces the run was "
                    "stepped in, from its log.txt: each run or restart, its rank count, "
                    "where it started and ended and how, its steps and wall time, and the "
                    "steps a killed piece lost and the next one computed again")
    i = sub.add_parser("info", help="print the resolved case, derived constants, counts")
    i.add_argument("case")
    i.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE")
    i.add_argument("--ranks", type=int, metavar="P", help="also print how P MPI ranks would "
                   "share the particles at t = 0 (parallel.decomposition): each rank's box, "
                   "owned and halo particles, neighbour ranks, and the work imbalance")
    d = sub.add_parser("diff", help="compare two particle-state files (final.h5) or two "
                       "checkpoints, particle by particle (matched by gid, so files "
                       "written on different rank counts compare), field by field; exit 0 "
                       "only if all fields are bit-identical")
    d.add_argument("a")
    d.add_argument("b")
    return ap


def cmd_info(args):
    import numba

    from .case_setup import build_grid, build_motion, check_ranks, plan_layout
    from .census import census_bytes, lattice_census
    from .derivation import lattice_rounding
    from .counting import count_particles
    from .kernels.wendland import kernel_constants
    from .memory_model import available, estimate, format_bytes, shortfall
    from .schemes import active_schemes, scheme_label
    from .simulation import resolved_case_toml
    if args.ranks is not None and args.ranks < 1:
        raise CaseError(f"--ranks {args.ranks}: at least 1")
    case = load_case(args.case, args.set)
    d = derive(case)
    counts = count_particles(case)       # (no particle is built for the counts)
    ranks, threads = args.ranks or 1, numba.get_num_threads()
    est = estimate(case, counts, ranks, threads)
    avail = available(ranks)
    verdict = shortfall(case, counts, est, avail)
    motion = build_motion(case)
    grid = build_grid(case, d, motion)
    layout = unfit = None
    if args.ranks is not None:    # (before any output: a rank count that fails prints none)
        check_ranks(case, grid, args.ranks)
        # the cuts balance the work of the particles at t = 0, counted by lattice
        # arithmetic (a few MB) unless the frame at t = 0 is turned: then binned from the
        # particles, block by block, into a dense census of the occupied cells
        need, here = census_bytes(case, grid, motion), available(1)
        if need > here.resident or (here.address is not None and need > here.address):
            unfit = (f"{format_bytes(need)} for the census of its cells; "
                     f"this machine has {format_bytes(here.resident)} ({here.source})"
                     + (f", this process may have {format_bytes(here.address)} of address "
                        f"space (RLIMIT_AS)" if here.address is not None else ""))
        else:
            layout = plan_layout(case, grid, lattice_census(case, grid, motion), args.ranks)
    print(resolved_case_toml(case))
    n = counts.total
    dt_est = d.dt_sound
    steps = case.time.t_end / dt_est
    print(f"# scheme: {scheme_label(case)}")
    for sch in active_schemes(case):
        print(f"#   {sch.label} (docs/theory.md {sch.theory}): " + "; ".join(sch.acts))
    print(f"# particles: {counts.fluid} fluid + {counts.wall} wall = {n}")
    if counts.carved:
        print(f"# obstacles carve {counts.carved} fluid lattice points out of the fill")
    print(f"# dimension: {d.dim}-D; kernel a_D = {kernel_constants(d.h, d.dim)[0]:.6g} "
          f"1/m^{d.dim}, particle volume dp^{d.dim}, interior <div r> = {d.dim}, "
          f"free-surface thresholds <div r>: splash < {d.posdiv_splash:g} (with under 0.4 "
          f"N0 fluid neighbours), candidates in [{d.posdiv_candidate_low:g}, "
          f"{d.posdiv_candidate_high:g}), neighbour cells 3^{d.dim}")
    for key, given, used in lattice_rounding(case):
        print(f"# {key} = {given:g} m is not a whole number of particles.dp = "
              f"{case.particles.dp:g} m: the lattice uses {used:g} m "
              f"({100 * (used - given) / given:+.2f} %)")
    volume = counts.fluid * case.particles.dp ** d.dim
    print(f"# fluid filled: depth {d.filled_depth:g} m (fluid.depth = {case.fluid.depth:g} m "
          f"on the lattice), volume {volume:.6g} m^{d.dim}"
          + (" (per metre of span)" if d.dim == 2 else ""))
    print(f"# cell grid: {' x '.join(map(str, grid.counts))} cells of {grid.cell:g} m "
          f"from ({', '.join(f'{v:g}' for v in grid.origin)})")
    if unfit is not None:
        print(f"# decomposition: not computed (its cuts balance the work of the particles "
              f"at t = 0; that needs about {unfit})")
    print(f"# estimated steps to t_end = {case.time.t_end:g} s: {math.ceil(steps)} "
          f"(dt ~ cfl h / c0 = {dt_est:.3e} s; faster flows take more)")
    print(f"# estimated work: {steps * n:.3g} particle-steps")
    where = f", assuming all {ranks} ranks on this machine" if ranks > 1 else ""
    print(f"# memory per rank on {ranks} rank{'s' if ranks > 1 else ''} (estimated from the "
          f"counts, docs/performance.md; each rank builds 1/P of the particles): "
          f"set-up {format_bytes(est.setup)}, stepping {format_bytes(est.stepping)}; "
          f"address space {format_bytes(est.setup_vm)} / {format_bytes(est.stepping_vm)} "
          f"with {threads} numba thread{'s' if threads > 1 else ''}")
    limit = "unlimited" if avail.address is None else \
        f"{format_bytes(avail.address)} (RLIMIT_AS)"
    print(f"# memory available per rank: {format_bytes(avail.resident)} ({avail.source}"
          f"{where}), address space {limit}: "
          + ("fits" if verdict is None else f"does not fit: {verdict}"))
    if layout is not None:
        print_layout(case, grid, *layout)
    return 0


def print_layout(case, grid, blocks, lc):
    """The figures of parallel.decomposition.layout_counts, as comment lines."""
    import numpy as np
    ranks = blocks.size
    method = case.parallel.decomposition
    axes = "xz" if grid.dim == 2 else "xyz"
    print(f"# decomposition ({method}) on {ranks} rank(s): work imbalance (largest rank's "
          f"work / mean) {lc.imbalance:.3f}; halo / owned particles {lc.halo.sum()} / "
          f"{lc.owned.sum()} = {lc.halo.sum() / max(lc.owned.sum(), 1):.3f}; neighbour "
          f"ranks per rank up to {max(len(q) for q in lc.neighbours)}")
    shown = range(ranks) if ranks <= 64 else (0, ranks - 1)
    for r in shown:
        box = ", ".join(f"{a} {lo}-{hi - 1}" for a, lo, hi in
                        zip(axes, blocks.lo[r], blocks.hi[r]))
        print(f"#   rank {r}: cells {box}; owned {lc.owned[r]}, halo {lc.halo[r]}, "
              f"{len(lc.neighbours[r])} neighbour ranks")
    if ranks > 64:
        for name, v in (("owned", lc.owned), ("halo", lc.halo),
                        ("neighbour ranks", np.array([len(q) for q in lc.neighbours]))):
            print(f"#   {name} per rank: min {v.min()}, mean {v.mean():.1f}, max {v.max()}")


def check_out_dir(path):
    """Every rank sees the same file system: refuse an output path that cannot be a run
    directory before any rank writes."""
    from pathlib import Path
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise CaseError(f"-o {path}: exists and is not a directory")
    parent = next((q for q in p.absolute().parents if q.exists()), None)
    if not p.exists() and parent is not None and not parent.is_dir():
        raise CaseError(f"-o {path}: {parent} is not a directory")


def _overrides(args):
    """--set overrides, with --t-end as time.t_end."""
    extra = [f"time.t_end={args.t_end!r}"] if args.t_end is not None else []
    return list(args.set) + extra


def cmd_run(args):
    from .simulation import Run
    check_out_dir(args.out)
    case = load_case(args.case, _overrides(args))
    Run(case, args.out, overwrite=args.overwrite).run(signals=args.signals)
    return 0


def cmd_restart(args):
    from .simulation import Run
    Run.restart(args.out, _overrides(args), new_timeseries=args.new_timeseries,
                accept_changed_inputs=args.accept_changed_inputs).run(signals=args.signals)
    return 0


def cmd_status(args):
    from .status import STATUS_NOTHING, run_status
    code, line = run_status(args.out)
    print(line, file=sys.stderr if code == STATUS_NOTHING else sys.stdout)
    if args.pieces:
        from .runlog import pieces_table, read_pieces
        print()
        print(pieces_table(read_pieces(args.out)), end="")
    return code


def read_particle_file(path):
    """(fields, attrs) of a state file or of a checkpoint (its checksums verified)."""
    from .io.checkpoint import FORMAT as CHECKPOINT_FORMAT, read_checkpoint
    from .io.state import file_format, read_state
    from .parallel import SerialDomain
    if file_format(path) == CHECKPOINT_FORMAT:
        return read_checkpoint(path, SerialDomain(None))
    return read_state(path)


def cmd_diff(args):
    from .io.state import diff_states, format_diff
    diffs = diff_states(args.a, args.b, read=read_particle_file)
    print(format_diff(diffs))
    same = all(x.identical for x in diffs)
    print("bit-identical" if same else "DIFFERENT")
    return 0 if same else 1


def main(argv=None):
    from .stopsignals import StopSignals
    # first thing for a run: from here on SIGTERM / SIGUSR1 / SIGINT / SIGHUP ask for a
    # clean stop instead of killing (the other commands keep the default actions)
    words = [a for a in sys.argv[1:] if not a.startswith("-")]
    running = bool(words) and words[0] in ("run", "restart")
    signals = StopSignals().install() if argv is None and running else None
    args = _parser().parse_args(argv)
    args.signals = signals
    from .integrator import RunStopped
    from .io.state import StateFileError, WriteError
    from .parallel import abort_all, world
    from .rundir import RunDirError
    # errors below are reached by every rank alike (same input, global reductions, errors
    # of rank-0 writes shared with all): report once, exit with the same code everywhere
    say = print if world()[0] == 0 else (lambda *a, **k: None)
    try:
        return {"run": cmd_run, "restart": cmd_restart, "status": cmd_status, "info": cmd_info,
                "diff": cmd_diff}[args.command](args)
    except (CaseError, StateFileError, RunDirError) as e:
        say(f"parsph: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    except RunStopped as e:
        say(f"parsph: run stopped: {e}", file=sys.stderr)
        return EXIT_PHYSICS
    except WriteError as e:
        say(f"parsph: run stopped: {e}", file=sys.stderr)
        return EXIT_WRITE
    except KeyboardInterrupt:
        say("parsph: interrupted", file=sys.stderr)
        return 130
    except Exception:
        # a failure on some ranks only (launched as `mpirun parsph ...`, without
        # `python -m mpi4py`): end every rank instead of leaving the others waiting
        if world()[1] > 1:
            import traceback
            traceback.print_exc()
            abort_all(1)
        raise


if __name__ == "__main__":
    sys.exit(main())
