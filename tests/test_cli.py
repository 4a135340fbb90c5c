"""The ``gtsam-handeye`` command and the shipped sample data."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np

from gtsam_handeye import cli
from gtsam_handeye.paper.sample_data import load_sample, make_sample


def test_shipped_sample_is_the_documented_simulation() -> None:
    # Equal to the last bits on one numpy build; another build's BLAS / libm may order the sums of the
    # simulation's matrix products differently (measured: 3e-16 apart with numpy 2.4.6), never by 1e-12.
    shipped, regenerated = load_sample(), make_sample()
    for name in ("base_T_tcp", "cam_T_target", "tcp_T_cam", "base_T_target"):
        np.testing.assert_allclose(getattr(shipped, name), getattr(regenerated, name), rtol=0, atol=1e-12)


def test_demo_prints_result_uncertainty_and_residuals(capsys) -> None:
    assert cli.main(["demo"]) == 0
    out = capsys.readouterr().out
    for needle in ("hand-eye tcp_T_cam", "1-sigma", "theta [deg]", "O_tra [mm]", "automatic weighting",
                   "error vs the known truth"):
        assert needle in out
    assert len([line for line in out.splitlines() if line.strip()[:2].strip().isdigit()]) >= 18


def test_demo_json_is_within_the_noise_of_the_truth(capsys) -> None:
    assert cli.main(["demo", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    deg, mm = out["error_vs_truth"]["hand_eye_deg_mm"]
    # The paper's noise (0.15 deg, 0.35 mm per reading) gives ~0.06 deg / 0.3 mm RMS for 18 stations.
    assert deg < 0.25 and mm < 1.2
    assert len(out["residuals"]) == 18


def test_console_script_entry_point() -> None:
    done = subprocess.run([sys.executable, "-m", "gtsam_handeye.cli", "demo", "--formulation", "AX=XB"],
                          capture_output=True, text=True, check=True)
    assert "AX=XB eye_in_hand" in done.stdout and "per-motion residuals" in done.stdout
