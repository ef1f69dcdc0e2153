"""The ``ropedreamer`` subcommands, one module each: ``add_parser(sub)`` adds the command's parser
(its ``func`` default is the module's ``run(args)``); :mod:`ropedreamer_core.cli` assembles them."""
