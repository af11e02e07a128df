"""The ``battle`` command line. Nothing in the package imports this module."""
