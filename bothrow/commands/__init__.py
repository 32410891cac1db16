"""Subcommands of the ``bothrow`` command line, one module each."""
