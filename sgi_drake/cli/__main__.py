"""``python -m sgi_drake.cli``: the console script."""

from . import run

run()
