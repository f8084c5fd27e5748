"""The public API: every name of ``mc_pin.__all__`` is there and does what its docstring says.

- each name in ``__all__`` resolves (the lazy ``Mechanism`` too) and has a docstring;
- ``mc_pin.load`` takes the names the command line takes, and files;
- ``__version__`` and ``mc-pin --version`` are the installed distribution's version, and
  ``python -m mc_pin`` is the same command line;
- importing mc_pin changes no environment variable and loads neither numpy nor Pinocchio.
"""

from __future__ import annotations

import json
import subprocess
import sys
from importlib import metadata

import pytest

import mc_pin
from mc_pin.cli import main
from mc_pin.robots import NAMES, resolve


@pytest.mark.parametrize("name", mc_pin.__all__)
def test_every_public_name_resolves_and_is_documented(name: str) -> None:
    value = getattr(mc_pin, name)
    if name != "__version__":
        assert value.__doc__, f"mc_pin.{name} has no docstring"


def test_all_lists_the_public_names_only() -> None:
    assert len(set(mc_pin.__all__)) == len(mc_pin.__all__)
    assert {"load", "Mechanism", "McPinError", "__version__"} <= set(mc_pin.__all__)
    assert issubclass(mc_pin.McPinError, Exception)
    assert isinstance(mc_pin.load("multicraft"), mc_pin.Mechanism)


@pytest.mark.parametrize("name", ["multicraft", "tricept", "ur5"])
def test_load_takes_the_command_line_names(name: str) -> None:
    by_name = mc_pin.load(name)
    by_path = mc_pin.load(resolve(name).path, tool=resolve(name).tool, xacro_args=resolve(name).xacro_args or None)
    assert by_name.tool_name == by_path.tool_name
    assert [j.name for j in by_name.arm] == [j.name for j in by_path.arm]
    assert by_name.model.nq == by_path.model.nq
    assert name in NAMES


def test_version_is_the_installed_metadata(capsys) -> None:
    assert mc_pin.__version__ == metadata.version("mc-pin")
    with pytest.raises(SystemExit) as exit_info:
        main(["--version"])
    assert exit_info.value.code in (0, None)
    assert capsys.readouterr().out.strip() == f"mc-pin {metadata.version('mc-pin')}"


@pytest.mark.parametrize("module", ["mc_pin", "mc_pin.cli"])
def test_python_dash_m_runs_the_command_line(module: str) -> None:
    """``python -m mc_pin`` (and ``-m mc_pin.cli``) is the ``mc-pin`` entry point: its version, and its one-line errors."""
    run = subprocess.run([sys.executable, "-m", module, "--version"], capture_output=True, text=True, timeout=120)
    assert (run.returncode, run.stdout.strip()) == (0, f"mc-pin {metadata.version('mc-pin')}")
    wrong = subprocess.run([sys.executable, "-m", module, "info", "--no-such-option"], capture_output=True, text=True, timeout=120)
    assert wrong.returncode == 2 and wrong.stderr.startswith("mc-pin: error: ") and len(wrong.stderr.strip().splitlines()) == 1


def test_import_has_no_process_wide_side_effects() -> None:
    probe = (
        "import json, os, sys; before = dict(os.environ); import mc_pin; "
        "print(json.dumps({'changed': sorted(k for k in set(before) | set(os.environ) if before.get(k) != os.environ.get(k)), "
        "'numpy': 'numpy' in sys.modules, 'pinocchio': 'pinocchio' in sys.modules, 'matplotlib': 'matplotlib' in sys.modules}))"
    )
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True).stdout
    assert json.loads(out) == {"changed": [], "numpy": False, "pinocchio": False, "matplotlib": False}
