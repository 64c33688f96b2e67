"""One module per ``hil`` subcommand, each with ``add_subparser(subparsers, common)``."""
