"""Run every script in examples/ and check what it prints and the errors its main() returns.

Each example simulates the paper's Sec. IV set-up with a fixed seed, so its numbers are deterministic;
the bounds below are margins around the values measured when the examples were written (quoted next to
each bound), not statistical claims. "Under the paper's noise" = 0.15 deg, 0.35 mm per robot reading.
"""

from __future__ import annotations

import contextlib
import importlib.util
import io
import re
import subprocess
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest

EXAMPLES_DIR = Path(__file__).resolve().parents[1] / "examples"
EXAMPLES = ("calibrate_axzb", "calibrate_axxb", "factors_in_existing_graph", "visual_odometry_joint")

# Accuracy of the hand-eye under the paper's noise (measured: at most 0.09 deg, 0.80 mm over the examples).
MAX_ROT_DEG = 1.0
MAX_TRA_MM = 2.0


def load_example(name: str) -> ModuleType:
    """Import examples/<name>.py as a fresh module (the examples dir is not a package)."""
    spec = importlib.util.spec_from_file_location(f"examples_{name}", EXAMPLES_DIR / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def runs() -> dict[str, tuple[str, dict[str, Any]]]:
    """Each example's (stdout, main() return value), run once for all tests of this file."""
    out: dict[str, tuple[str, dict[str, Any]]] = {}
    for name in EXAMPLES:
        module = load_example(name)
        buffer = io.StringIO()
        with contextlib.redirect_stdout(buffer):
            result = module.main()
        out[name] = (buffer.getvalue(), result)
    return out


@pytest.mark.parametrize("name", EXAMPLES)
def test_example_is_a_script(name: str, runs: dict[str, tuple[str, dict[str, Any]]]) -> None:
    """``python examples/NAME.py`` runs main() and prints what main() prints when imported."""
    done = subprocess.run([sys.executable, str(EXAMPLES_DIR / f"{name}.py")], capture_output=True, text=True,
                          check=True, timeout=300)
    assert done.stdout == runs[name][0]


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
