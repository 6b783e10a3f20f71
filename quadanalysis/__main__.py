"""``python -m quadanalysis``: the same as the ``quadanalysis`` command."""

from quadanalysis.cli import run

run()
