"""The ``imucal`` command line: a thin click layer over the :mod:`imucal` library."""
