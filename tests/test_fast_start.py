"""A fast start: the command line imports only what the command runs.

Checked as a property of the process (which modules are loaded), not as a
time: ``mc-pin --help`` loads neither numpy nor Pinocchio, showing a robot
(``mc-pin info``) loads no optimiser, no plotting, no autodiff and no worker
pool, and a calibration loads the optimiser only: no plotting, autodiff,
worker pool or scipy.stats.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from conftest import simulate_paper

#: What no command that only loads a robot needs (each costs 0.05-0.5 s to import).
HEAVY = ("scipy", "scipy.optimize", "casadi", "matplotlib", "joblib", "loky", "threadpoolctl")


def _loaded_after(args: list[str], also: tuple[str, ...] = ()) -> dict[str, bool]:
    """Run ``mc-pin ARGS`` in a fresh interpreter; which of HEAVY (and numpy, pinocchio, importlib.metadata, ``also``) it loaded."""
    probe = (
        "import json, sys\n"
        "from mc_pin.cli import main\n"
        "try:\n"
        f"    main({args!r})\n"
        "except SystemExit as stop:\n"
        "    assert stop.code in (0, None), stop.code\n"
        f"sys.stderr.write(json.dumps({{m: m in sys.modules for m in {(*HEAVY, 'numpy', 'pinocchio', 'importlib.metadata', *also)!r}}}))\n"
    )
    run = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    return json.loads(run.stderr.strip().splitlines()[-1])


def test_help_loads_neither_numpy_nor_pinocchio() -> None:
    """Nor package metadata: the version is looked up only for ``--version``."""
    loaded = _loaded_after(["--help"])
    assert not any(loaded.values()), [m for m, yes in loaded.items() if yes]


def test_info_loads_the_robot_and_nothing_heavy() -> None:
    loaded = _loaded_after(["info", "multicraft"])
    assert loaded["pinocchio"]  # the probe really loaded and assembled a robot
    assert not any(loaded[m] for m in HEAVY), [m for m in HEAVY if loaded[m]]


def test_calibrate_loads_the_optimiser_and_nothing_else_heavy(tmp_path: Path) -> None:
    """The whole default calibration (level selection, report): scipy.optimize, not plotting, autodiff or workers."""
    data, truth = tmp_path / "d.csv", tmp_path / "t.json"
    simulate_paper(data, truth, 1, poses=20, noise_pos=1e-4, noise_rot=1.7e-4)
    args = ["calibrate", "multicraft", str(data), "--out", str(tmp_path / "c.urdf"), "--report", str(tmp_path / "r.json")]
    loaded = _loaded_after(args, also=("scipy.stats",))
    assert loaded["scipy.optimize"] and (tmp_path / "c.urdf").exists()  # the probe really calibrated
    unused = [m for m in ("casadi", "matplotlib", "joblib", "loky", "threadpoolctl", "scipy.stats") if loaded[m]]
    assert not unused, unused


def test_numpy_lapack_stand_in_agrees_with_scipy() -> None:
    """Before SciPy is loaded the closure solver uses numpy.linalg behind LAPACK's signatures: same answers."""
    import numpy as np
    from scipy.linalg import lapack

    from mc_pin.closure import _NUMPY_LAPACK

    rng = np.random.default_rng(3)
    matrix, rhs = rng.normal(size=(9, 9)), rng.normal(size=(9, 4))
    assert np.allclose(_NUMPY_LAPACK.dgesv(matrix, rhs)[2], lapack.dgesv(matrix, rhs)[2], rtol=1e-12, atol=1e-12)
    assert np.allclose(_NUMPY_LAPACK.dgesdd(rhs, compute_uv=0)[1], lapack.dgesdd(rhs, compute_uv=0)[1], rtol=1e-12)
    singular = np.ones((3, 3))
    assert _NUMPY_LAPACK.dgesv(singular, np.ones(3))[3] > 0  # info > 0, as LAPACK reports a singular matrix


def test_estimation_does_not_load_scipy_stats() -> None:
    """The fit test's chi-square quantile comes from scipy.special, the level selection's signed-rank test from
    numpy (mc_pin.selection.signed_rank_greater): every calibration starts without scipy.stats."""
    probe = "import sys, mc_pin.estimation, mc_pin.selection; print('scipy.stats' in sys.modules, 'scipy.optimize' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["False", "True"]


def test_jacobians_loads_autodiff_and_not_the_optimiser() -> None:
    """Comparing the Jacobians (CasADi's among them) fits nothing: no scipy.optimize, plotting or workers."""
    loaded = _loaded_after(["jacobians", "multicraft", "--poses", "2"])
    assert loaded["casadi"]  # the probe really ran the autodiff method
    unused = [m for m in ("scipy.optimize", "matplotlib", "joblib", "loky", "threadpoolctl") if loaded[m]]
    assert not unused, unused
