"""The result schema: to_dict() is JSON, from_dict() reads it back exactly, bad files are refused."""

from __future__ import annotations

import json

import numpy as np
import pytest

import gtsam_handeye as ghe
from gtsam_handeye.results import SCHEMA, SCHEMA_VERSION
from helpers import make_data


@pytest.fixture(scope="module", params=["AX=ZB", "AX=XB"])
def result(request: pytest.FixtureRequest) -> ghe.CalibrationResult:
    d = make_data("eye_in_hand", 0, 1)
    return ghe.calibrate(d.base_T_tcp, d.cam_T_target, formulation=request.param)


def test_round_trip_through_json_is_exact(result: ghe.CalibrationResult) -> None:
    back = ghe.CalibrationResult.from_dict(json.loads(json.dumps(result.to_dict())))
    assert back.hand_eye.equals(result.hand_eye, 1e-15) and back.robot_world.equals(result.robot_world, 1e-15)
    np.testing.assert_array_equal(back.covariance_hand_eye, result.covariance_hand_eye)
    np.testing.assert_array_equal(back.covariance_robot_world, result.covariance_robot_world)
    np.testing.assert_array_equal(back.residuals, result.residuals)
    assert (back.sigma_rot, back.sigma_tra) == (result.sigma_rot, result.sigma_tra)
    assert back.weighting_history == result.weighting_history
    assert back.motion_pairs == result.motion_pairs and back.formulation == result.formulation
    assert back.initial_costs == result.initial_costs and back.sigmas_estimated == result.sigmas_estimated
    assert back.covariance_check == result.covariance_check  # AX=ZB: the sandwich's test; AX=XB: {}
    assert bool(result.covariance_check) == (result.formulation == "AX=ZB")


def test_schema_is_versioned_and_names_the_frames(result: ghe.CalibrationResult) -> None:
    d = result.to_dict()
    assert d["schema"] == SCHEMA and d["schema_version"] == SCHEMA_VERSION
    assert d["hand_eye"]["name"] == "tcp_T_cam" and d["robot_world"]["name"] == "base_T_target"
    assert len(d["residuals"]) == len(result.residuals)
    assert ("motion" in d["residuals"][0]) == (result.formulation == "AX=XB")


def test_from_dict_refuses_other_files_and_newer_versions(result: ghe.CalibrationResult) -> None:
    d = result.to_dict()
    with pytest.raises(ValueError, match="not a calibration result"):
        ghe.CalibrationResult.from_dict({"poses": []})
    with pytest.raises(ValueError, match="schema_version 99 is not supported"):
        ghe.CalibrationResult.from_dict({**d, "schema_version": 99})
    with pytest.raises(ValueError, match="'robot_noise' is missing"):
        ghe.CalibrationResult.from_dict({k: v for k, v in d.items() if k != "robot_noise"})
    with pytest.raises(ValueError, match="positive finite"):
        ghe.CalibrationResult.from_dict({**d, "robot_noise": {**d["robot_noise"], "sigma_rot_rad": 0.0}})
    with pytest.raises(ValueError, match="setup must be one of"):
        ghe.CalibrationResult.from_dict({**d, "setup": "eye_on_hand"})
    with pytest.raises(ValueError, match="covariance_check must be a mapping"):
        ghe.CalibrationResult.from_dict({**d, "covariance_check": [1, 2]})
    bad = {**d["hand_eye"], "matrix": (2 * np.eye(4)).tolist()}
    with pytest.raises(ValueError, match="hand_eye.matrix is not a rigid transform"):
        ghe.CalibrationResult.from_dict({**d, "hand_eye": bad})


def test_text_lists_every_row_and_flags_outliers(result: ghe.CalibrationResult) -> None:
    text = ghe.format_result(result)
    unit = "station" if result.formulation == "AX=ZB" else "motion"
    assert f"per-{unit} residuals" in text and "hand-eye tcp_T_cam" in text
    table = text.split("theta [deg]  O_tra [mm]\n")[1].splitlines()
    assert len([line for line in table if not line.startswith("warning")]) == len(result.residuals)
    assert text.count("OUTLIER") == int(result.outliers.sum())


def test_version_1_files_read_as_a_metric_camera_on_one_clock(result: ghe.CalibrationResult) -> None:
    d = result.to_dict()
    old = {k: v for k, v in d.items() if k not in ("camera_scale", "time_offset", "formulation_reason")}
    back = ghe.CalibrationResult.from_dict({**old, "schema_version": 1})
    assert back.scale == 1.0 and back.scale_std is None and back.time_offset is None
    assert d["camera_scale"] == {"scale_m_per_unit": 1.0, "std": None, "estimated": False}
    with pytest.raises(ValueError, match="scale_m_per_unit must be positive"):
        ghe.CalibrationResult.from_dict({**d, "camera_scale": {"scale_m_per_unit": -2.0}})
