"""Run the command line as ``python -m imucal``."""

from commands.main import main

if __name__ == "__main__":
    main()
