"""Command-line interface (``kneectl``); composes the layers (typer and rich are core
dependencies; the extras' packages are imported lazily, a missing one named in one line)."""
