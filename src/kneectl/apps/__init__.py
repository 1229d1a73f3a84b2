"""What each command does: ``kneectl recognize``, ``run``, ``trajectory``, ``table``,
``evaluate`` - the files they write and the plots they draw.

Imports everything below it (runtime, datasets, evaluation, reports); imported only by
:mod:`kneectl.cli`, which parses the command line and calls one function here. May use the
extras' packages (matplotlib, scipy, wfdb, ezc3d, dask...; see :mod:`kneectl._extras`), imported
lazily.
"""
