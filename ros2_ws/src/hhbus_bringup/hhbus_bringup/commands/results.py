"""``hhbus results``: the README's results table, regenerated (default cycle, SORT 1-3, VECTO urban 9 m).

Runs `hhbus compare` (in-process, 100 Hz, every variant, and the DP bounds) on each cycle, the HST
drive variants of QUASI_STATIC_BESIDE once more on the quasi-static plant in the same process pool
(issue 13: the QS columns), and the model-mismatch study on one cycle; writes docs/results.md with
one table per cycle, the mismatch table and the figures of the default cycle into docs/figures/,
and replaces the table between the results markers of README.md. Every run (each cycle's variants,
the QS runs, the DP bounds, the mismatch plants) goes to one process pool, the costliest first, a
line per run on stderr; each variant on the compiled loop where it compiles (hhbus_analysis.loop_choice).
docs/results.md also gets the band of the headline savings from bench/results/band.json (bench/band.py).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from hhbus_bringup.commands import add_maps_argument, data_directory

NAME = "results"
# issue 13: the variants that decide the saving, also run on the quasi-static plant (the table's QS columns)
QUASI_STATIC_BESIDE = ("fixed", "ideal", "fuzzy", "fuzzy_thesis", "fuzzy+regen")
SUMMARY_QUASI_STATIC = (("energy_electric_kwh", "QS energy kWh", "{:.3f}"), ("saving_pct", "QS saving vs fixed", "{:+.1f} %"))
BEGIN, END = "<!-- results:begin -->", "<!-- results:end -->"


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(NAME, help="regenerate the README's results table (default cycle and SORT 1-3)",
                              description=__doc__.split("\n\n")[1])
    p.add_argument("--cycles", default="bogota_urban,sort1,sort2,sort3,vecto_urban_9m", help="comma-separated cycles")
    p.add_argument("--transmission", default=None, metavar="T[,T]",
                   help="only the variants of these transmissions: hst, power_split, electric (default: all)")
    p.add_argument("--mismatch", type=int, default=5, metavar="N",
                   help="plants of the model-mismatch study (default 5, dynamic plant: ~15 min; 0: none)")
    p.add_argument("--mismatch-cycle", default="sort1", help="its cycle (default sort1)")
    p.add_argument("--strategy", action="append", default=[], metavar="NAME",
                   help="add a strategy plugin (or path/to/file.py:ClassName, NAME+regen) to the variants and "
                        "the mismatch study (docs/plugins.md); repeatable")
    p.add_argument("--root", type=Path, default=None,
                   help="repository root whose README.md and docs/ are rewritten (default: this checkout)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="processes of the one pool every run goes to (default: one per core)")
    p.add_argument("--loop", default=None, metavar="LOOP",
                   help="auto (default: the compiled loop wherever a variant compiles) | compiled | objects")
    add_maps_argument(p)
    return p


def _atomic_write(path: Path, text: str) -> None:
    from hhbus_common.files import atomic_write  # deferred (./hhbus --help): PyYAML (~80 ms) in hhbus_common.files
    atomic_write(path, text)


def summary_table(all_results: dict) -> str:
    """One row per cycle and variant; the QS columns: the same variant on the quasi-static plant
    (`.quasi_static`), "-" where it ran quasi-static already (the bounds) or is not in QUASI_STATIC_BESIDE;
    the ripple columns: e-motor speed and electric power ripple in steady cruise (issue 24,
    hhbus_analysis.control_quality), "-" for the bounds."""
    # deferred (./hhbus --help): the studies import numba and the physics
    from hhbus_analysis.compare import format_value, quasi_static_values, thesis_text

    lines = ["| cycle | variant | energy kWh | kWh/km | saving vs fixed | QS energy kWh | QS saving vs fixed | % of bound | "
             "speed error | e-motor speed error | EM speed ripple | power ripple | thesis |",
             "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- |"]
    for cycle, results in all_results.items():
        for r in results:
            s = r.summary
            qs_energy, qs_saving = quasi_static_values(r, SUMMARY_QUASI_STATIC)
            lines.append(f"| {cycle} | {r.variant} | {format_value('{:.3f}', s['energy_electric_kwh'])} | "
                         f"{format_value('{:.3f}', s['kwh_per_km'])} | {format_value('{:+.1f} %', s['saving_pct'])} | "
                         f"{qs_energy} | {qs_saving} | "
                         f"{format_value('{:.0f} %', s.get('saving_pct_of_bound'))} | "
                         f"{format_value('{:.2f} %', s['speed_error_pct'])} | {format_value('{:.2f} %', s['em_speed_error_pct'])} | "
                         f"{format_value('{:.2f} %', s.get('em_speed_ripple_pct'))} | {format_value('{:.2f} %', s.get('power_ripple_pct'))} | "
                         f"{thesis_text(r.variant)} |")
    return "\n".join(lines)


BAND_FILE = Path("bench") / "results" / "band.json"  # bench/band.py (issue 26)


def band_section(root: Path) -> list[str]:
    """docs/results.md's section on the sensitivity band of the headline savings, from bench/band.py's
    JSON under `root` (none where it is not there): per cycle the closed-loop saving of ideal and fuzzy
    with its band, beside the backward kernel's band quoted before."""
    import json

    path = root / BAND_FILE
    if not path.is_file():
        return []
    band = json.loads(path.read_text())
    lines = ["## The band of the headline savings (issue 26)", "",
             f"`tools/env.sh python bench/band.py` (commit {band.get('commit', '?')}): the saving against `fixed` in the "
             "closed loop of the table above (fuzzy driver, the strategy, the dynamic plant with the whole-cycle "
             "losses, 100 Hz, the map built at the committed size for each parameter point), one parameter at a time: "
             "gear 3/5, e-motor iron loss x 0.5/1.5, oil viscosity x 0.6/1.5, leakage x 0.5/2, mass 4,600/6,600 kg "
             "(maps/studies/band_ideal.yaml, band_fuzzy.yaml). The last column: the band quoted before, the backward "
             "`ideal` kernel without the whole-cycle losses (maps/studies/sensitivity.yaml, commit 8baead3).", "",
             "| cycle | ideal saving | ideal band | fuzzy saving | fuzzy band | before: backward ideal (band) |",
             "| --- | ---: | ---: | ---: | ---: | ---: |"]
    for cycle, by in band.get("bands", {}).items():
        cells = []
        for strategy in ("ideal", "fuzzy"):
            b = by.get(strategy)
            cells += [f"{b['nominal_pct']:.1f} %", f"{b['min_pct']:.1f} .. {b['max_pct']:.1f} %"] if b else ["-", "-"]
        old = band.get("backward_before", {}).get(cycle)
        cells.append(f"{old['nominal_pct']:.1f} % ({old['min_pct']:.1f} .. {old['max_pct']:.1f} %)" if old else "-")
        lines.append(f"| {cycle} | " + " | ".join(cells) + " |")
    return lines + [""]


def run(args: argparse.Namespace) -> int:
    # the studies import numba and the physics: not at the CLI's start
    from hhbus_analysis import compare as cmp
    from hhbus_analysis import mismatch as mm
    from hhbus_analysis.batch import init_worker as init_batch_worker, run_scenario_here
    from hhbus_analysis.study_pool import Job, Progress, run_jobs
    from hhbus_bringup.cli import repo_root
    from hhbus_driver.cycles import load_cycle

    root = args.root or repo_root()
    cycles = [c.strip() for c in args.cycles.split(",") if c.strip()]
    data = data_directory(args)
    for name in args.strategy:  # a plugin's variant (hhbus_analysis.variants), checked before any run
        cmp.parse_variant(name)
    variants = cmp.select_transmissions(cmp.VARIANTS + tuple(args.strategy), args.transmission)
    # every run of every cycle, the DP bounds and the mismatch study's plants on one process pool
    # (hhbus_analysis.study_pool), the costliest first, a line per run on stderr
    per_cycle = {cycle: cmp.variant_jobs(cycle, variants, dt=0.01, maps_dir=data, quasi_static=QUASI_STATIC_BESIDE,
                                         loop=args.loop, bounds=True) for cycle in cycles}
    jobs = [job for cycle_jobs in per_cycle.values() for job in cycle_jobs]
    if args.mismatch:
        draws, mm_variants, scenarios = mm.study_scenarios(args.mismatch_cycle, args.mismatch, 0,
                                                           mm.DEFAULT_VARIANTS + tuple(args.strategy), 0.01)
        seconds = load_cycle(args.mismatch_cycle).duration
        jobs += [Job(run_scenario_here, (s,), {}, f"mismatch {args.mismatch_cycle} {s['changes']['strategy']} "
                     f"plant {s['plant']['index']}", seconds) for s in scenarios]
    started = time.perf_counter()
    print(f"results: {len(jobs)} runs ({', '.join(cycles)}"
          f"{f'; mismatch {args.mismatch} plants on {args.mismatch_cycle}' if args.mismatch else ''})",
          file=sys.stderr, flush=True)
    done = run_jobs(jobs, args.workers, progress=Progress(len(jobs), "results"), initializer=init_batch_worker,
                    initargs=(data, None, None, None))
    print(f"results: {len(jobs)} runs in {time.perf_counter() - started:.1f} s", file=sys.stderr, flush=True)
    all_results, at = {}, 0
    for cycle, cycle_jobs in per_cycle.items():
        all_results[cycle] = cmp.collect(cycle_jobs, done[at:at + len(cycle_jobs)], variants)
        at += len(cycle_jobs)
    figures = cmp.plot_comparison(all_results[cycles[0]], root / "docs" / "figures" / "results", cycles[0])
    table = summary_table(all_results)
    doc = ["# Results: section 8 of the thesis, reproduced", "",
           "Regenerated by `./hhbus results` (in-process closed loop, 100 Hz: fuzzy driver, strategy, plant).",
           "Saving is against `fixed` (Dm = Dp = 1, the thesis' HST without optimisation).",
           "The QS columns: the same variant on the quasi-static plant, its saving against the quasi-static `fixed`; "
           "\"-\" where the variant runs quasi-static already (the bounds) or is not run twice.", "", table, ""]
    for cycle, results in all_results.items():
        doc += [f"## {cycle}", "", cmp.table_text(results, markdown=True), "",
                "Control quality (issue 24; definitions in [controller.md](controller.md#control-quality)):", "",
                cmp.table_text(results, markdown=True, columns=cmp.CONTROL_COLUMNS), ""]
    if args.mismatch:
        study = mm.study(args.mismatch_cycle, args.mismatch, 0, 0.01, "dynamic", draws, mm_variants, done[at:])
        figures += mm.plot_mismatch(study, root / "docs" / "figures" / "results")
        doc += [f"## Model mismatch ({args.mismatch_cycle}, {args.mismatch} plants, seed 0, {study['plant_model']} plant)", "",
                "`./hhbus compare --cycle " + args.mismatch_cycle + f" --mismatch {args.mismatch} --seed 0`: viscosity, "
                "leakage and e-motor iron loss each x U(0.7, 1.3), passenger load U(0, 3,672 kg), sensor noise and lag "
                "x U(0.5, 2); the controllers keep the nominal model. Mean +- sample standard deviation.", "",
                mm.table_text(study, markdown=True), ""]
    doc += band_section(root)
    doc += [f"![{p.name}](figures/results/{p.name})" for p in figures]
    _atomic_write(root / "docs" / "results.md", "\n".join(doc) + "\n")
    readme = root / "README.md"
    text = readme.read_text()
    if BEGIN in text and END in text:
        head, rest = text.split(BEGIN, 1)
        _, tail = rest.split(END, 1)
        _atomic_write(readme, f"{head}{BEGIN}\n{table}\n{END}{tail}")
        print(f"updated the results table in {readme}")
    print(table)
    print(f"wrote {root / 'docs' / 'results.md'}")
    return 0
