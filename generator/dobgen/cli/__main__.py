"""``python -m dobgen.cli``: the command line."""

from dobgen.cli import main

if __name__ == "__main__":
    main(prog_name="dobgen")
