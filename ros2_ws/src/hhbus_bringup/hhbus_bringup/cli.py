"""The hhbus command-line interface: ``./hhbus <command> [options]``.

Each subcommand lives in its own module ``hhbus_bringup.commands.<name>`` exposing

    add_parser(subparsers) -> argparse.ArgumentParser   # registers the subcommand
    run(args) -> int                                     # does the work, returns exit status

and is listed, in help order, in :data:`COMMANDS` below. Adding a command is adding
its module and one line here. A listed module that does not exist yet is skipped; one
that fails to import is still listed and, when invoked, reports its import error
(exit 1), so one broken command never breaks the others.

User errors (:class:`hhbus_common.errors.HhbusError`, whose message names the input)
are printed as one line ``hhbus: error: <message>`` on stderr, exit status 2.
Core code never imports rclpy; commands that need ROS import it inside ``run``.
"""
from __future__ import annotations

import argparse
import importlib
import os
import sys
import traceback
from pathlib import Path
from types import ModuleType

from hhbus_common.errors import HhbusError
from hhbus_common.process_exit import exit_process

PROG = "hhbus"

#: (command name, module, one-line help used when the module cannot be imported)
COMMANDS: tuple[tuple[str, str, str], ...] = (
    ("run", "hhbus_bringup.commands.run", "run a scenario (default: bogota_urban, fuzzy control) and record it"),
    ("size", "hhbus_bringup.commands.size", "component sizing against a driving cycle"),
    ("select", "hhbus_bringup.commands.select", "component selection over the catalogue (figs 6.3-6.6)"),
    ("sweep", "hhbus_bringup.commands.sweep", "parameter sweeps and sensitivity studies on Dask"),
    ("efficiency", "hhbus_bringup.commands.efficiency", "efficiency maps of pump, motor and e-motor"),
    ("maps", "hhbus_bringup.commands.maps", "build or inspect the optimisation maps"),
    ("compare", "hhbus_bringup.commands.compare", "compare displacement strategies on a cycle"),
    ("loops", "hhbus_bringup.commands.loops", "loop analysis: gain and phase margins over the map and the cruise points"),
    ("results", "hhbus_bringup.commands.results", "regenerate the README's results table (default cycle and SORT 1-3)"),
    ("report", "hhbus_bringup.commands.report", "summary and plots of a recorded run"),
    ("replay", "hhbus_bringup.commands.replay", "replay a recorded bag onto the graph"),
    ("export", "hhbus_bringup.commands.export", "export a run to MF4, Parquet or CSV (channels with units)"),
    ("bag", "hhbus_bringup.commands.bag", "bag info DIR | bag recover DIR: what a bag holds; repair a killed recorder's bag"),
    ("fmu", "hhbus_bringup.commands.fmu", "the plant as an FMI 2.0 co-simulation FMU: export, check"),
    ("can-bench", "hhbus_bringup.commands.can_bench", "the CAN bench simulator (the plant core behind a CAN bus)"),
    ("info", "hhbus_bringup.commands.info", "print the parameter set and the environment"),
)


def repo_root() -> Path:
    """The repository root: $HHBUS_ROOT (set by tools/env.sh), else found above this file."""
    env = os.environ.get("HHBUS_ROOT")
    if env:
        return Path(env)
    here = Path(__file__).resolve()
    for parent in here.parents:
        if (parent / "ros2_ws" / "src").is_dir() and (parent / "requirements.txt").is_file():
            return parent
    return Path.cwd()


def _load_command(module_name: str) -> tuple[ModuleType | None, str | None]:
    """Import one command module: (module, None), (None, None) if absent, (None, error) if broken."""
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name is not None and module_name.startswith(exc.name):
            return None, None  # the command's module itself does not exist (yet)
        return None, f"{type(exc).__name__}: {exc}"
    except Exception as exc:  # a bug in the command module must not break the others
        return None, "".join(traceback.format_exception_only(type(exc), exc)).strip()
    for attr in ("add_parser", "run"):
        if not callable(getattr(module, attr, None)):
            return None, f"{module_name} has no callable {attr}()"
    return module, None


def _broken(name: str, error: str):
    def run(_args: argparse.Namespace) -> int:
        print(f"{PROG}: command {name!r} is unavailable: {error}", file=sys.stderr)
        return 1
    return run


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The CLI's parser: every command's, or only `command`'s when it is given (the invoked one: the
    other command modules, with their imports, ~1 s, are then not loaded)."""
    parser = argparse.ArgumentParser(
        prog=PROG,
        description=(
            "Bench for the series hydrostatic transmission of an electric city bus "
            "(ROS 2 Jazzy node graph, fuzzy driver and displacement controller, MCAP recording)."),
        epilog=f"Run '{PROG} <command> --help' for the options of one command.",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="<command>", title="commands")
    for name, module_name, fallback_help in COMMANDS:
        if command is not None and name != command:
            continue
        module, error = _load_command(module_name)
        if module is not None:
            sub = module.add_parser(subparsers)
            if sub is None or sub.get_default("_run") is None:
                (sub or subparsers.choices[name]).set_defaults(_run=module.run)
        elif error is not None:
            sub = subparsers.add_parser(name, help=f"{fallback_help} [unavailable: import failed]")
            sub.set_defaults(_run=_broken(name, error))
    return parser


def _invoked(argv: list[str]) -> str | None:
    """The command `argv` names (its first word), None for none or an unknown one."""
    name = argv[0] if argv else None
    return name if any(command == name for command, _m, _h in COMMANDS) else None


def _prestart(argv: list[str]) -> None:
    """The invoked command's `prestart(argv)`, if its module has one, before the parser is built:
    compare starts its process pool's forkserver there (issue 26)."""
    name = _invoked(argv)
    for command, module_name, _ in COMMANDS:
        if command == name:
            module, _error = _load_command(module_name)
            hook = getattr(module, "prestart", None)
            if callable(hook):
                hook(list(argv[1:]))


def _stop_prestarted_pool() -> None:
    """End the process pool's forkserver a `prestart` hook started, if it runs: after a usage error it
    would go on importing and warming kernels for seconds after this process exited."""
    forkserver = sys.modules.get("multiprocessing.forkserver")
    pid = getattr(getattr(forkserver, "_forkserver", None), "_forkserver_pid", None)
    if pid:
        import signal
        try:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
        except (ProcessLookupError, ChildProcessError):
            pass
        forkserver._forkserver._forkserver_pid = None


def main(argv: list[str] | None = None) -> int:
    # the CLI draws into files: the Agg backend, chosen here and nowhere in the library (issue 27)
    os.environ.setdefault("MPLBACKEND", "Agg")
    words = list(sys.argv[1:] if argv is None else argv)
    _prestart(words)
    parser = build_parser(_invoked(words))
    try:
        args = parser.parse_args(argv)
    except SystemExit:   # a usage error (exit 2) or --help (exit 0): a prestarted pool is not needed
        _stop_prestarted_pool()
        raise
    run = getattr(args, "_run", None)
    if run is None:
        parser.print_help(sys.stderr if args.command is None else sys.stdout)
        return 2
    try:
        status = run(args)
    except HhbusError as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        _stop_prestarted_pool()
        return 2
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0
    return int(status or 0)


def _exit(status: int) -> None:
    """End the process with `status`. After a command whose module sets ``FAST_EXIT`` (its outputs all
    written and closed by then: compare, results) the interpreter's teardown of numba's and LLVM's
    objects (0.5 s) is skipped: the atexit handlers run, stdout and stderr are flushed, then os._exit."""
    name = _invoked(sys.argv[1:])
    module = next((sys.modules.get(m) for c, m, _h in COMMANDS if c == name), None)
    if getattr(module, "FAST_EXIT", False):
        exit_process(status)
    sys.exit(status)


if __name__ == "__main__":
    _exit(main())
