#!/usr/bin/env python
"""FIGAROH side of ``scripts/compare_figaroh.py``: run inside FIGAROH's own virtual environment.

Not part of mc-pin and never imports it: ``compare_figaroh.py`` (run with the
mc-pin venv's python) simulates the data, writes it to a folder and runs this
file with ``.bench/figaroh-venv/bin/python``.  Everything goes through files:

    python figaroh_driver.py IN_FOLDER OUT_JSON

``IN_FOLDER/spec.json``::

    {"urdf": "/.../ur10_robot.urdf", "tool_frame": "tool0",
     "joints": ["shoulder_pan_joint", ...], "sd_pos": 5e-05, "sd_rot": 1e-04,
     "runs": [{"name": "N50-pos-structural", "data": "N50", "position_only": true,
               "method": "structural"}, ...]}

``IN_FOLDER/data.npz``: for each data set ``D`` named in the runs,
``D_q`` (N x 6, rad), ``D_pos`` (N x 3, m, measured tool positions, world),
``D_rpy`` (N x 3, rad, measured tool orientations, Pinocchio's
``matrixToRpy``); and ``val_q`` (M x 6), the held-out validation postures.

For each run this writes FIGAROH's measurement CSV (``x1 y1 z1 [phix1 phiy1
phiz1]`` and one column per joint) and its unified YAML, then does what a
FIGAROH user does: subclass ``BaseCalibration``, override ``cost_function``
(SE3 log-map residuals weighted by the measurement SDs), set
``known_baseframe`` / ``known_tipframe`` = False on ``calib_config`` (the YAML
has no key for them), ``initialize()``, ``solve()``.  Then it predicts the
tool position at the validation postures with ``calc_updated_fkm`` and the
fitted parameters.

``OUT_JSON``: per run, the parameter names and values, the timings (model
load, ``initialize`` = data loading + parameter selection, the least-squares
fit alone = ``solve_optimisation``, the whole ``solve()``), the solver report
and the predicted validation positions.  FIGAROH's own terminal report goes to
``IN_FOLDER/<run>.log``.
"""

from __future__ import annotations

import contextlib
import json
import sys
import time
import traceback
from pathlib import Path
from types import SimpleNamespace

import numpy as np


def _yaml(run: dict, spec: dict, csv_path: Path, count: int) -> str:
    measurable = [True, True, True] + [not run["position_only"]] * 3
    estimation = "" if run["method"] == "structural" else f"\n      estimation:\n        method: {run['method']}"
    return f"""# written by scripts/figaroh_driver.py (mc-pin's comparison with FIGAROH)
robot:
  name: "ur10"
  properties:
    joints:
      active_joints: {json.dumps(spec["joints"])}
tasks:
  calibration:
    enabled: true
    type: kinematic_calibration
    parameters:
      calibration_level: "full_params"
      include_non_geometric: false
      outlier_threshold: 0.05{estimation}
    kinematics:
      base_frame: "universe"
      tool_frame: "{spec["tool_frame"]}"
    measurements:
      markers:
        - name: "tool"
          reference_joint: "{spec["joints"][-1]}"
          measurable_dof: {json.dumps(measurable)}
      poses:
        base_pose: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        tool_pose: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    data:
      source_file: "{csv_path}"
      validation_data_file: ""
      sample_configurations_file: ""
      number_of_samples: {count}
"""


def _write_csv(path: Path, joints: list[str], q: np.ndarray, pos: np.ndarray, rpy: np.ndarray, position_only: bool) -> None:
    import pandas as pd

    columns = {"x1": pos[:, 0], "y1": pos[:, 1], "z1": pos[:, 2]}
    if not position_only:
        columns.update({"phix1": rpy[:, 0], "phiy1": rpy[:, 1], "phiz1": rpy[:, 2]})
    columns.update({name: q[:, k] for k, name in enumerate(joints)})
    pd.DataFrame(columns).to_csv(path, index=False, float_format="%.17g")


def run_one(run: dict, spec: dict, arrays, folder: Path) -> dict:
    import pinocchio as pin
    from figaroh.calibration.base_calibration import BaseCalibration
    from figaroh.calibration.calibration_tools import calc_updated_fkm

    sd_pos, sd_rot = float(spec["sd_pos"]), float(spec["sd_rot"])

    class UR10Calibration(BaseCalibration):
        """FIGAROH's documented pattern: a robot class overriding cost_function."""

        def cost_function(self, var):
            estimated = calc_updated_fkm(self.model, self.data, var, self.q_measured, self.calib_config)
            residuals = self._compute_logmap_residuals(self.PEE_measured, estimated, position_frame="world")
            return self.apply_measurement_weighting(residuals, pos_weight=1.0 / sd_pos, orient_weight=1.0 / sd_rot)

    name, data = run["name"], run["data"]
    q, pos, rpy = arrays[f"{data}_q"], arrays[f"{data}_pos"], arrays[f"{data}_rpy"]
    csv_path = folder / f"{name}.csv"
    yaml_path = folder / f"{name}.yaml"
    _write_csv(csv_path, spec["joints"], q, pos, rpy, run["position_only"])
    yaml_path.write_text(_yaml(run, spec, csv_path, len(q)), encoding="utf-8")

    calls = {"cost": 0}

    def calibrate():
        timings: dict[str, float] = {}
        start = time.perf_counter()
        model = pin.buildModelFromUrdf(spec["urdf"])
        robot = SimpleNamespace(model=model, data=model.createData(), q0=pin.neutral(model))
        timings["load_s"] = time.perf_counter() - start
        with open(folder / f"{name}.log", "w", encoding="utf-8") as log, contextlib.redirect_stdout(log):
            calib = UR10Calibration(robot, str(yaml_path))
            calib.calib_config["known_baseframe"] = False
            calib.calib_config["known_tipframe"] = False
            t0 = time.perf_counter()
            calib.initialize()
            timings["initialize_s"] = time.perf_counter() - t0

            fit = {}
            inner, cost = calib.solve_optimisation, calib.cost_function

            def timed_solve_optimisation(*args, **kwargs):
                calls["cost"] = 0
                t, cpu = time.perf_counter(), time.process_time()
                try:
                    return inner(*args, **kwargs)
                finally:
                    fit["seconds"] = time.perf_counter() - t
                    fit["cpu_seconds"] = time.process_time() - cpu
                    fit["calls"] = calls["cost"]

            def counted_cost(var):
                calls["cost"] += 1
                return cost(var)

            calib.solve_optimisation = timed_solve_optimisation
            calib.cost_function = counted_cost
            t0 = time.perf_counter()
            result = calib.solve(method="lm", enable_logging=False)
            timings["solve_call_s"] = time.perf_counter() - t0
            timings["fit_s"] = fit["seconds"]
            timings["fit_cpu_s"] = fit["cpu_seconds"]
        timings["total_s"] = time.perf_counter() - start
        return calib, result, timings, fit["calls"]

    # Timings: the best of ``repeat`` identical runs (a shared machine's load
    # only ever adds time); the results are those of the first run.
    calib, result, timings, cost_calls = calibrate()
    for _ in range(int(spec.get("repeat", 1)) - 1):
        again = calibrate()[2]
        timings = {k: min(v, again[k]) for k, v in timings.items()}

    names = list(calib.calib_config["param_name"])
    q_val = arrays["val_q"]
    config = dict(calib.calib_config, NbSample=len(q_val))
    predicted = calc_updated_fkm(calib.model, calib.data, np.asarray(result.x), q_val, config)
    ndof = int(calib.calib_config["calibration_index"])
    predicted = predicted.reshape(ndof, len(q_val))[:3].T  # x, y, z rows first
    report = getattr(calib, "estimation_report", None) or {}
    return {
        "name": name,
        "method": run["method"],
        "position_only": run["position_only"],
        "parameters": names,
        "values": [float(v) for v in result.x],
        "absorbed": list(calib.calib_config.get("absorbed_param_name") or []),
        "estimated_noise": report.get("noise_std"),
        "success": bool(result.success),
        "status": int(result.status),
        "message": str(result.message),
        "nfev": int(result.nfev),
        "njev": None if getattr(result, "njev", None) is None else int(result.njev),
        "cost_calls_in_fit": int(cost_calls),
        "training_rmse_m": float(calib.evaluation_metrics["rmse"]),
        "outliers": list(map(int, calib.outlier_indices)),
        "timings": timings,
        "validation_positions": predicted.tolist(),
    }


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print(__doc__.split("\n\n")[0], file=sys.stderr)
        print("usage: figaroh_driver.py IN_FOLDER OUT_JSON", file=sys.stderr)
        return 2
    folder, out = Path(argv[0]), Path(argv[1])
    t_import = time.perf_counter()
    import figaroh  # noqa: F401  (import time reported separately)
    from figaroh.calibration import base_calibration  # noqa: F401

    import_s = time.perf_counter() - t_import
    spec = json.loads((folder / "spec.json").read_text(encoding="utf-8"))
    arrays = dict(np.load(folder / "data.npz"))
    results = []
    for run in spec["runs"]:
        try:
            results.append(run_one(run, spec, arrays, folder))
        except Exception as error:  # one failed run must not hide the others
            results.append({"name": run["name"], "method": run["method"], "error": f"{type(error).__name__}: {error}",
                            "traceback": traceback.format_exc()})
        print(f"figaroh driver: {run['name']} done", file=sys.stderr, flush=True)
    from importlib.metadata import version

    document = {"figaroh_version": version("figaroh"), "pinocchio_version": version("pin"), "import_s": import_s, "runs": results}
    tmp = out.with_suffix(out.suffix + ".tmp")
    tmp.write_text(json.dumps(document), encoding="utf-8")
    tmp.replace(out)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
