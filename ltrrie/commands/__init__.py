"""One module per sub-command group; see :mod:`ltrrie.cli`."""
