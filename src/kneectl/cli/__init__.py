"""Command-line interface (``kneectl``); composes the layers, imports the analysis extras."""
