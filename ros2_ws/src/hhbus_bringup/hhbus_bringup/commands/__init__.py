"""Subcommands of the hhbus CLI: one module each, with add_parser(subparsers) and run(args) -> int.

See hhbus_bringup.cli.COMMANDS for the list and its order.
"""
from __future__ import annotations

from pathlib import Path

MAPS_HELP = ("the data directory: parameter YAMLs, driver.fis, hst_controller.fis, optimal_map.npz "
             "(default: the repository's maps/, or $HHBUS_MAPS_DIR)")


def add_maps_argument(parser) -> None:
    """The one ``--maps DIR`` flag every command takes."""
    parser.add_argument("--maps", metavar="DIR", type=Path, default=None, help=MAPS_HELP)


def data_directory(args):
    """The DataDirectory of ``args.maps``, resolved and checked once (ParameterError names a missing file)."""
    # deferred: hhbus_common.data_directory (dataclasses and what it pulls in, ~0.15 s) loads when a
    # command runs, not when ./hhbus --help imports every command module (this package first)
    from hhbus_common.data_directory import DataDirectory

    return DataDirectory.resolve(getattr(args, "maps", None))
