"""The `circform` command line. Subcommands live in modules listed in main.SUBCOMMANDS."""
