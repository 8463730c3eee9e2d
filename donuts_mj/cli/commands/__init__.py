"""One module per ``donuts`` sub-command: each defines ``add_arguments(parser)`` and ``run(args)``."""
