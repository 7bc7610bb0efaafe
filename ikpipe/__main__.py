"""``python -m ikpipe`` runs the command line."""

from .cli import app

app(prog_name="ikpipe")
