"""``python -m kneectl``: the ``kneectl`` command (the console script's entry point)."""

if __name__ == "__main__":  # importing the module (a tool that imports every one) runs nothing
    from kneectl.cli.app import main

    main()
