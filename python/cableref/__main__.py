"""``python -m cableref``: the command line."""

from cableref.cli import main

main()
