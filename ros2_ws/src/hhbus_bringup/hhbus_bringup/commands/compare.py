"""``hhbus compare``: every strategy on one cycle, side by side with the thesis (section 8).

Runs fixed, ideal, fuzzy and pi (drive mode), fuzzy+regen (regenerative braking and launch
assist from the accumulator), electric (the same bus and e-motor on a fixed reduction) and
power_split, power_split+regen (the power-split transmission, docs/power_split.md) in the
in-process closed loop, or through the ROS graph with --graph (thesis too: its driver_node runs
the thesis' driver; electric stays in-process); --transmission keeps the variants of the named
transmissions. Prints the table and writes compare.json, compare.md and the figures into --out.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import sys
import tempfile
from pathlib import Path

from hhbus_bringup.commands import add_maps_argument, data_directory
from hhbus_common.errors import ArgumentError

NAME = "compare"
FAST_EXIT = True  # its outputs are written and closed when run() returns (hhbus_bringup.cli._exit)


def prestart(argv: list[str]) -> None:
    """Before the CLI builds its parser (hhbus_bringup.cli): start the process pool's forkserver, so its
    imports, the kernels' warm-up and matplotlib's import run while this process imports the rest (issue
    26). Not for --help, --graph, --mismatch (its own pool) or --workers 1 (no pool)."""
    if {"-h", "--help", "--graph"} & set(argv) or any(a == "--mismatch" or a.startswith("--mismatch=") for a in argv):
        return
    for i, a in enumerate(argv):
        value = a.split("=", 1)[1] if a.startswith("--workers=") else argv[i + 1] if a == "--workers" and i + 1 < len(argv) else None
        if value is not None and value.strip() == "1":
            return
    if (os.cpu_count() or 1) == 1:
        return
    # deferred: the pool's module only where a forkserver is started
    from hhbus_analysis.study_pool import prestart as start_forkserver
    start_forkserver(figures=True)


def _workers(text: str) -> int:
    """--workers: a positive number of processes (hhbus_analysis.batch.check_workers)."""
    # deferred: numpy, numba and the loop's modules load after prestart has started the forkserver, and not at ./hhbus --help (issue 26)
    from hhbus_analysis.batch import check_workers
    try:
        return check_workers(int(text))
    except (ValueError, ArgumentError) as exc:
        raise argparse.ArgumentTypeError(f"{text!r} is not a positive number of processes") from exc


def add_parser(subparsers) -> argparse.ArgumentParser:
    # deferred: the registry (its strategies' modules) only when compare's parser is built, not for another command
    from hhbus_analysis.variants import VARIANTS, choices_text

    p = subparsers.add_parser(NAME, help="compare displacement strategies on a cycle",
                              description=__doc__.split("\n\n")[1])
    p.add_argument("--cycle", default="bogota_urban", help="built-in cycle name or CSV path (default bogota_urban)")
    p.add_argument("--variants", default=",".join(VARIANTS),
                   help=f"comma-separated variants (default: all named ones): {choices_text()}")
    p.add_argument("--strategy", action="append", default=[], metavar="NAME",
                   help="add a strategy to --variants: a plugin (hhbus.strategies entry point) or "
                        "path/to/file.py:ClassName, NAME+regen with regeneration (docs/plugins.md); repeatable")
    p.add_argument("--transmission", default=None, metavar="T[,T]",
                   help="only the variants of these transmissions: hst, power_split, electric (default: all)")
    p.add_argument("--rate", type=float, default=100.0, help="control rate, Hz (10-1000, default 100)")
    p.add_argument("--graph", action="store_true", help="run each variant through the ROS 2 node graph (lockstep)")
    p.add_argument("--out", type=Path, default=None, help="output directory (default runs/compare-<cycle>)")
    p.add_argument("--workers", type=_workers, default=None,
                   help="parallel processes (default: one per core); --mismatch runs its plants through "
                        "hhbus_analysis.batch.run_batch with this many")
    p.add_argument("--plant-model", default=None, metavar="MODEL",
                   help="dynamic | quasi_static (default: plant.model in the data directory's dynamics.yaml)")
    p.add_argument("--coast-policy", default=None, metavar="POLICY",
                   help="the coast policy of every HST variant, fixed too (hold | destroke | freewheel; "
                        "default: each strategy's own, shown in the table's coast column)")
    p.add_argument("--mismatch", type=int, default=None, metavar="N",
                   help="run the variants (default fixed,ideal,fuzzy,pi,fuzzy_thesis) on N plants whose parameters "
                        "differ from the controllers' (viscosity, leakage, iron loss +-30 %%, load 0..3,672 kg, sensor "
                        "noise and lag): mean and spread, mismatch.json/.md/.png (issue 14)")
    p.add_argument("--seed", type=int, default=0, help="seed of the --mismatch draws (default 0)")
    p.add_argument("--no-bound", action="store_true",
                   help="skip the dynamic-programming bounds dp_bound and dp_bound_regen (issue 14)")
    p.add_argument("--loop", default=None, metavar="LOOP",
                   help="in-process: auto (default; the compiled loop wherever the variant compiles, the Python "
                        "objects else: hhbus_analysis.loop_choice) | compiled | objects; the summary's `loop` says which ran")
    add_maps_argument(p)
    return p


def _json_safe(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    return value


def run(args: argparse.Namespace) -> int:
    # deferred: numpy, numba and the loop's modules load after prestart has started the forkserver, and not at ./hhbus --help (issue 26)
    from hhbus_analysis import compare as cmp
    from hhbus_driver.cycles import load_cycle

    if not 10.0 <= args.rate <= 1000.0:
        raise ArgumentError(f"--rate {args.rate:g} Hz is outside 10..1000 Hz")
    variants = tuple(v.strip() for v in args.variants.split(",") if v.strip()) + tuple(args.strategy)
    for v in variants:  # a named variant, a registered strategy or a file spec (hhbus_analysis.variants)
        try:
            cmp.parse_variant(v)
        except ArgumentError as exc:
            raise ArgumentError(f"--variants: {exc}") from None
    variants = cmp.select_transmissions(variants, args.transmission)
    from hhbus_hst_ctrl.strategies import COAST_POLICIES  # deferred: as cmp above
    if args.coast_policy is not None and args.coast_policy not in COAST_POLICIES:
        raise ArgumentError(f"--coast-policy: unknown policy {args.coast_policy!r} (choose from {', '.join(COAST_POLICIES)})")
    if args.graph and "electric" in variants:
        print("hhbus compare: 'electric' has no graph counterpart (no graph plant); it runs in-process",
              file=sys.stderr)
    cycle = load_cycle(args.cycle)  # validates a user CSV before any run starts
    data = data_directory(args)
    if args.mismatch is not None:
        return _run_mismatch(args, cycle, data, variants)
    from hhbus_plant.params import load_parameters  # deferred: as cmp above
    plant_model = cmp.with_plant_model(load_parameters(data), args.plant_model).plant.model
    out = args.out or Path("runs") / f"compare-{cycle.name}"
    dt = 1.0 / args.rate

    def progress(done, total, name):
        print(f"compare: {done}/{total} done ({name})", file=sys.stderr, flush=True)

    if args.graph:
        from hhbus_bringup.compare_graph import compare_graph  # deferred: rclpy, only with --graph
        results = compare_graph(args.cycle, variants, args.rate, data, progress=progress, plant_model=plant_model,
                                coast_policy=args.coast_policy)
    else:
        # the runs and the DP bounds on the quasi-static plant (hhbus_analysis.dp_bound) on one pool, which
        # draws the figures too, one per job, each as soon as the runs it plots are in (_Figures)
        # deferred: as cmp above
        from hhbus_analysis.compare_plots import FIGURES, draw_figure
        from hhbus_analysis.study_pool import Progress, StudyPool
        jobs = cmp.variant_jobs(args.cycle, variants, dt, data, plant_model, (), args.coast_policy, 0.0, args.loop,
                                not args.no_bound)
        tmp = _temporary(out)
        try:
            figures = _Figures(jobs, variants, tmp, cycle.name)
            runs, drawn = Progress(len(jobs), NAME), Progress(len(FIGURES), f"{NAME} figures")
            with StudyPool(args.workers) as pool:
                # the DP bounds here, while the workers start (their kernels are not the loop's)
                paths = pool.run(jobs, progress=lambda job, r, seconds: (drawn if job.fn is draw_figure else runs)(
                    job, r, seconds), follow=figures, here=lambda job: job.fn is cmp.bound_results)[len(jobs):]
            paths = sorted(paths, key=lambda p: FIGURES.index(p.name))
            return _report(args, cycle, figures.rows, plant_model, out, tmp, paths)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
    if args.graph and not args.no_bound:  # the DP bounds on the quasi-static plant (hhbus_analysis.dp_bound)
        print("compare: the DP bounds (drive only, with the accumulator) ...", file=sys.stderr, flush=True)
        results += cmp.bound_results(args.cycle, maps_dir=data)
        cmp.add_savings(results)
        cmp.add_bound_shares(results)
    return _report(args, cycle, results, plant_model, out, _temporary(out))


def _temporary(out: Path) -> Path:
    """The directory the outputs are written into before it becomes `out` (renamed at the end)."""
    out.parent.mkdir(parents=True, exist_ok=True)
    return Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}-"))


class _Figures:
    """compare's figures as follow-up jobs of its runs (StudyPool.run's `follow`, issue 26): each figure
    as soon as the runs it draws are in (compare_plots.figure_needs), while the other runs go on; the
    energy bars (and any figure left) once every result is in, from compare.collect's rows (`.rows`)."""

    def __init__(self, jobs, variants, directory: Path, cycle_name: str):
        from hhbus_analysis.compare_plots import figure_needs  # deferred: as run()'s

        self.jobs, self.variants, self.directory, self.cycle_name = jobs, variants, directory, cycle_name
        self.results: list = [None] * len(jobs)
        self.done: set = set()
        unique = len(set(variants)) == len(variants)  # a variant named twice: every figure at the end
        self.needs = figure_needs(variants)
        self.waiting = {name: (need if unique else None) for name, need in self.needs.items()}
        self.rows = None

    def __call__(self, i: int, result) -> list:
        # deferred: as run()'s
        from hhbus_analysis import compare as cmp
        from hhbus_analysis.compare_plots import figure_jobs

        self.results[i] = result
        runs = [(job, r) for job, r in zip(self.jobs, self.results) if r is not None and job.fn is cmp.run_variant]
        self.done = {r.variant for _, r in runs}
        if all(r is not None for r in self.results):
            self.rows = cmp.collect(self.jobs, self.results, self.variants)
            names, self.waiting = list(self.waiting), {}
            return figure_jobs(self.rows, self.directory, self.cycle_name, names)
        ready = [name for name, need in self.waiting.items() if need is not None and need <= self.done]
        out = []
        for name in ready:
            del self.waiting[name]
            partial = [r for _, r in runs if r.variant in self.needs[name]]
            out += figure_jobs(partial, self.directory, self.cycle_name, [name])
        return out


def _report(args, cycle, results, plant_model: str, out: Path, tmp: Path, figures=None) -> int:
    """The tables on stdout; compare.json, compare.md and the figures (`figures`: already drawn into
    `tmp`; None: drawn here) into `tmp`, which then becomes `out` (all at once)."""
    from hhbus_analysis import compare as cmp  # deferred: as run()'s

    mode = "ROS 2 graph, lockstep" if args.graph else "in-process"
    print(f"\n{cycle.name} ({cycle.duration:.0f} s, {cycle.distance / 1e3:.2f} km), {mode}, {args.rate:g} Hz\n")
    print(cmp.table_text(results))
    print("\ncontrol quality (docs/controller.md):\n")
    print(cmp.table_text(results, columns=cmp.CONTROL_COLUMNS))

    try:
        if figures is None:
            figures = cmp.plot_comparison(results, tmp, cycle.name)
        data = {"cycle": cycle.name, "mode": mode, "rate_hz": args.rate, "plant_model": plant_model,
                "variants": {r.variant: _json_safe(r.summary) for r in results}}
        (tmp / "compare.json").write_text(json.dumps(data, indent=2))
        (tmp / "compare.md").write_text(cmp.markdown_report(results, cycle.name, figures, mode))
        if out.exists():
            shutil.rmtree(out)
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    print(f"\nwrote {out}/compare.json, compare.md and {len(figures)} figures")
    return 0


def _run_mismatch(args, cycle, data, variants) -> int:
    """`--mismatch N`: hhbus_analysis.mismatch, table on stdout, mismatch.json/.md/.png in --out."""
    # deferred: as run()'s
    from hhbus_analysis import compare as cmp
    from hhbus_analysis import mismatch as mm
    from hhbus_common.files import atomic_write

    if args.graph:
        raise ArgumentError("--mismatch runs in-process; leave out --graph")
    if args.variants == ",".join(cmp.VARIANTS):
        variants = mm.DEFAULT_VARIANTS + tuple(args.strategy)
    model = args.plant_model or "dynamic"
    out = args.out or Path("runs") / f"mismatch-{cycle.name}"

    def progress(done, total):
        print(f"mismatch: {done}/{total} runs", file=sys.stderr, flush=True)

    result = mm.mismatch(args.cycle, args.mismatch, seed=args.seed, variants=variants, dt=1.0 / args.rate,
                         maps_dir=data, workers=args.workers, plant_model=model, progress=progress)
    text = mm.table_text(result)
    print(f"\n{cycle.name}: {args.mismatch} mismatched plants, seed {args.seed}, {model} plant, {args.rate:g} Hz"
          f" (mean +- sample std)\n\n{text}")
    out.mkdir(parents=True, exist_ok=True)
    atomic_write(out / "mismatch.json", json.dumps(_json_safe(result), indent=2))
    figures = mm.plot_mismatch(result, out)
    atomic_write(out / "mismatch.md", f"# Model mismatch on `{cycle.name}`\n\n{args.mismatch} plants, seed {args.seed}, "
                 f"{model} plant: mean +- sample standard deviation\n\n{mm.table_text(result, markdown=True)}\n\n"
                 + "\n".join(f"![{Path(f).name}]({Path(f).name})" for f in figures) + "\n")
    print(f"\nwrote {out}/mismatch.json, mismatch.md and {len(figures)} figure(s)")
    return 0
