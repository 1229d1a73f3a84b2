"""``python -m kneectl``: the ``kneectl`` command (the console script's entry point)."""

from kneectl.cli.app import main

main()
