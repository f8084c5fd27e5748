"""The ``mc-pin`` command line.

Every command takes MODEL first: a robot file or folder, or a name
(``multicraft``, ``multicraft6``, ``ur5``, ``ur10``, ``panda``...).  Where MODEL
is the only positional argument it may be left out and means the bundled
MultiCraft.  A user's mistake ends as one line on stderr,
``mc-pin: error: <where>: <what> (<hint>)``, and exit status 2.

The commands, one module per group, each parsing its options, calling the
library and printing (in ``mc-pin --help`` order):

- :mod:`~mc_pin.cli.model`: ``info``, ``jacobians`` (a robot model);
- :mod:`~mc_pin.cli.calibration`: ``simulate``, ``calibrate``;
- :mod:`~mc_pin.cli.validation`: ``validate``, ``crossval``, ``report``;
- :mod:`~mc_pin.cli.compensation`: ``compensate``;
- :mod:`~mc_pin.cli.design`: ``sensitivity``, ``plan`` (experiment design);
- :mod:`~mc_pin.cli.paper`: ``paper-study``.

Outputs: every command is registered with :func:`~mc_pin.cli.app.command`
(not ``app.command``), which runs it inside an :class:`mc_pin.outputs.Outputs`
set, and starts by declaring what it reads and writes with
:func:`~mc_pin.cli.app.declare`, before any work::

    declare([model_path, data], ("--out", out, "urdf"), ("--json", json, "json"))

Declared outputs are checked at once (not an input, not each other, folder
writable...), staged while the command runs, and written together when it
returns; an error or Ctrl-C writes nothing.  ``--json -`` is standard output
(the command's messages then go to stderr).
"""

from __future__ import annotations

# The command modules register their commands on import, in this order (mc-pin --help's).
# isort: off
from . import model, calibration, validation, compensation, design, paper  # noqa: F401
# isort: on
from .app import app, command, declare, main

__all__ = ["app", "command", "declare", "main"]
