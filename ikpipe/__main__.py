"""``python -m ikpipe`` runs the command line."""

from .cli import run

run()
