"""Benchmarks as commands: ``ltrrie bench NAME ...`` prints JSON. One module per benchmark in this package, found
automatically; a module defines ``HELP`` (one line), ``add_arguments(parser)`` and ``run(args) -> dict | list``."""
