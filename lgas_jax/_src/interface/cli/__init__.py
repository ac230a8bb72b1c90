"""The ``lgas`` command line, one module per command."""
