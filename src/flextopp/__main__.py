"""``python -m flextopp``: the command line."""

from .app.entry import run

run()
