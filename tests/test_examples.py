"""Run every script in examples/ and check what it prints and the errors its main() returns.

Each example runs once per session, as a script in its own interpreter (all four at the same time): its
source is executed as ``__main__`` up to its guard ``if __name__ == "__main__": main()``, whose ``main()``
the driver calls itself to keep the returned errors (:data:`DRIVER`).

Each example simulates the paper's Sec. IV set-up with a fixed seed, so its numbers are deterministic;
the bounds below are margins around the values measured when the examples were written (quoted next to
each bound), not statistical claims. "Under the paper's noise" = 0.15 deg, 0.35 mm per robot reading.
"""

from __future__ import annotations

import ast
import json
import os
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

EXAMPLES_DIR = Path(__file__).resolve().parents[1] / "examples"
EXAMPLES = ("calibrate_axzb", "calibrate_axxb", "factors_in_existing_graph", "visual_odometry_joint")

# Accuracy of the hand-eye under the paper's noise (measured: at most 0.09 deg, 0.80 mm over the examples).
MAX_ROT_DEG = 1.0
MAX_TRA_MM = 2.0

#: The arguments each example runs with: ``--quick`` shortens visual_odometry_joint's part 2 (2 s of
#: recording instead of 4: about 5x faster, the same output lines and checks).
ARGS = {"visual_odometry_joint": ["--quick"]}

#: What ``python examples/NAME.py ARGS`` does (argv, the script's folder first on sys.path, its source run
#: as ``__main__``), except that the guard's ``main()`` is called here, its return value written as JSON.
DRIVER = """
import ast, json, os, sys
path, out, args = sys.argv[1], sys.argv[2], sys.argv[3:]
tree = ast.parse(open(path, encoding="utf-8").read(), path)
sys.argv, sys.path[0] = [path, *args], os.path.dirname(path)
module = ast.Module(body=tree.body[:-1], type_ignores=[])
namespace = {"__name__": "__main__", "__file__": path, "__builtins__": __builtins__}
exec(compile(module, path, "exec"), namespace)
result = namespace["main"]()
with open(out, "w") as f:
    json.dump(result, f)
"""


def guard(name: str) -> str:
    """The example's last statement, as source."""
    tree = ast.parse((EXAMPLES_DIR / f"{name}.py").read_text(encoding="utf-8"))
    return ast.unparse(tree.body[-1])


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[str, dict[str, Any]]]:
    """Each example's (stdout, main() return value): every example run once, all at the same time."""
    folder = tmp_path_factory.mktemp("examples")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(EXAMPLES_DIR.parent),
                                                                        os.environ.get("PYTHONPATH")]))}
    procs = {name: subprocess.Popen([sys.executable, "-c", DRIVER, str(EXAMPLES_DIR / f"{name}.py"),
                                     str(folder / f"{name}.json"), *ARGS.get(name, [])], stdout=subprocess.PIPE,
                                    stderr=subprocess.PIPE, text=True, env=env)
             for name in EXAMPLES}
    out: dict[str, tuple[str, dict[str, Any]]] = {}
    for name, proc in procs.items():
        stdout, stderr = proc.communicate(timeout=600)
        assert proc.returncode == 0, f"{name}: exit status {proc.returncode}\n{stderr}"
        out[name] = (stdout, json.loads((folder / f"{name}.json").read_text()))
    return out


@pytest.mark.parametrize("name", EXAMPLES)
def test_example_is_a_script(name: str, runs: dict[str, tuple[str, dict[str, Any]]]) -> None:
    """``python examples/NAME.py`` runs main(): the file ends with the guard the driver stands in for."""
    assert guard(name) == "if __name__ == '__main__':\n    main()"
    assert runs[name][0]


@pytest.mark.parametrize("name", EXAMPLES)
def test_example_runs_and_reports(name: str, runs: dict[str, tuple[str, dict[str, Any]]]) -> None:
    stdout, result = runs[name]
    assert len(stdout.splitlines()) >= 8
    assert "deg" in stdout and "mm" in stdout
    assert "nan" not in stdout.lower()
    assert isinstance(result, dict) and result
    assert all(isinstance(v, float) for v in result.values()), result


def test_calibrate_axzb(runs: dict[str, tuple[str, dict[str, Any]]]) -> None:
    stdout, e = runs["calibrate_axzb"]
    for heading in ("1-sigma", "weighting history", "per-station residuals", "error vs truth"):
        assert heading in stdout
    # One residual line per station (18), between the table header and the next blank line.
    table = stdout.split("station  theta [deg]  O_tra [mm]\n")[1].split("\n\n")[0]
    assert len(table.splitlines()) == 18
    # Measured: hand-eye 0.076 deg, 0.67 mm; robot-world 0.084 deg, 0.15 mm.
    assert e["hand_eye_rot_deg"] < MAX_ROT_DEG and e["hand_eye_tra_mm"] < MAX_TRA_MM
    assert e["robot_world_rot_deg"] < MAX_ROT_DEG and e["robot_world_tra_mm"] < MAX_TRA_MM


def test_calibrate_axxb(runs: dict[str, tuple[str, dict[str, Any]]]) -> None:
    stdout, e = runs["calibrate_axxb"]
    assert "17 consecutive motions" in stdout and "153 motions" in stdout
    # Measured: 0.037 deg, 0.21 mm.
    assert e["hand_eye_rot_deg"] < MAX_ROT_DEG and e["hand_eye_tra_mm"] < MAX_TRA_MM
    # The hand-built factors are the same estimator as calibrate(formulation="AX=XB") (measured: 0).
    assert e["by_hand_vs_calibrate_rot_deg"] < 1e-6 and e["by_hand_vs_calibrate_tra_mm"] < 1e-5
    # Noise model #2 favours AX=XB on consecutive motions (paper Sec. IV); measured 0.21 mm vs 0.45 mm
    # (AX=ZB) and 0.42 mm (all pairs).
    assert e["hand_eye_tra_mm"] < e["axzb_tra_mm"]
    assert e["hand_eye_tra_mm"] < e["all_pairs_tra_mm"]


def test_factors_in_existing_graph(runs: dict[str, tuple[str, dict[str, Any]]]) -> None:
    stdout, e = runs["factors_in_existing_graph"]
    assert "same objects True, same errors True" in stdout
    # The user's factors are the very same objects with bit-identical errors after the re-weighting.
    assert e["user_factors_same_objects"] == 1.0 and e["user_factors_same_errors"] == 1.0
    # Measured: hand-eye 0.091 deg, 0.80 mm.
    assert e["hand_eye_rot_deg"] < MAX_ROT_DEG and e["hand_eye_tra_mm"] < MAX_TRA_MM
    assert e["robot_world_rot_deg"] < MAX_ROT_DEG and e["robot_world_tra_mm"] < MAX_TRA_MM
    # ISAM2 matches batch over every variable. Measured 1.8e-7 deg, 1.1e-6 mm: batch stops when the
    # weighting ratio changes by < 1e-3, ISAM2 sits on the fixed point; 1-sigma is ~0.025 deg, 0.2 mm.
    assert e["isam2_vs_batch_rot_deg"] < 1e-5
    assert e["isam2_vs_batch_tra_mm"] < 1e-4


def test_visual_odometry_joint(runs: dict[str, tuple[str, dict[str, Any]]]) -> None:
    stdout, e = runs["visual_odometry_joint"]
    assert re.search(r"two-step\s+\d", stdout) and re.search(r"joint\s+\d", stdout)
    # Measured: joint 0.089 deg, 0.57 mm; two-step 0.096 deg, 0.62 mm.
    for method in ("joint", "two_step"):
        assert e[f"{method}_hand_eye_rot_deg"] < MAX_ROT_DEG
        assert e[f"{method}_hand_eye_tra_mm"] < MAX_TRA_MM
    # The joint solve does not take the VO drift as exact: robot-world 0.56 mm vs 1.16 mm (this seed).
    assert e["joint_robot_world_tra_mm"] < 2.0
    assert e["joint_robot_world_tra_mm"] < e["two_step_robot_world_tra_mm"]
    # Part 2 (--quick: 61 frames). Measured: scale 2.0021 +- 0.0408 (truth 2), offset 30.15 +- 0.63 ms
    # (truth 30), hand-eye 6.8 mm (the closed-form start's 32 mm), drift 0.96 mm per frame and axis (truth 1).
    assert abs(e["vo_scale"] - 2.0) < 3 * e["vo_scale_std"]
    assert abs(e["vo_offset_ms"] - 30.0) < 3 * e["vo_offset_std_ms"]
    assert e["vo_hand_eye_tra_mm"] < e["vo_start_hand_eye_tra_mm"]
    assert 0.5 < e["vo_drift_tra_mm"] < 2.0
