"""``python -m mc_pin.cli``: the ``mc-pin`` command line."""

from . import main

main()
