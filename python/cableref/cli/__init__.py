"""The ``cableref`` command line; ``python -m cableref`` runs it too."""

from cableref.cli.app import app, main

__all__ = ["app", "main"]
