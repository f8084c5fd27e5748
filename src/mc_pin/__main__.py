"""``python -m mc_pin``: the ``mc-pin`` command line."""

from .cli import main

main()
