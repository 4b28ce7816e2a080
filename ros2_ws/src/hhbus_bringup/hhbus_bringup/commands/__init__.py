"""Subcommands of the hhbus CLI: one module each, with add_parser(subparsers) and run(args) -> int.

See hhbus_bringup.cli.COMMANDS for the list and its order.
"""
