"""fraglab.cli: the ``fraglab`` command."""
