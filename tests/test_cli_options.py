"""The command line in its own terms: ``--stride``, ``--robust none|auto|...``, and every refusal's remedy
written as the flag that does it (docs/options.md)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from gtsam_handeye import cli
from gtsam_handeye.files import write_poses
from gtsam_handeye.paper import simulation as sim
from helpers import run


@pytest.fixture
def files(tmp_path: Path) -> Path:
    d = sim.simulate(4, noise_model=1)
    write_poses(tmp_path / "robot.csv", d.base_T_tcp)
    write_poses(tmp_path / "camera.csv", d.cam_T_target)
    return tmp_path


def _calibrate(files: Path, capsys, *extra: str) -> tuple[int, str, str]:
    return run(["calibrate", str(files / "robot.csv"), str(files / "camera.csv"), "-q", *extra], capsys)


def test_stride_takes_every_kth_station(files: Path, capsys) -> None:
    code, out, err = _calibrate(files, capsys, "--stride", "2", "--json")
    assert code == 0, err
    data = json.loads(out)
    assert data["inputs"]["stations"] == 9 and data["options"]["stride"] == 2
    assert [r["robot_row"] for r in data["residuals"]] == list(range(2, 20, 2))  # file rows (the header is row 1)


def test_stride_must_be_a_positive_count(files: Path, capsys) -> None:
    with pytest.raises(SystemExit) as info:
        cli.main(["calibrate", str(files / "robot.csv"), str(files / "camera.csv"), "--stride", "0"])
    assert info.value.code == 2 and "--stride" in capsys.readouterr().err


@pytest.mark.parametrize("extra, flags", [
    (["--pairs", "all"], ["--formulation AX=XB", "--pairs"]),
    (["--formulation", "drift", "--robust", "huber"], ["--formulation drift", "--robust auto", "--robust none"]),
    (["--scale", "estimate", "--noise", "paper"], ["--scale estimate", "--noise auto", "--noise paper"]),
    (["--camera-covariances", "cov.npy", "--formulation", "AX=XB"], ["--formulation AX=ZB", "--camera-covariances"]),
])
def test_refusals_name_the_flags(files: Path, capsys, extra: list[str], flags: list[str]) -> None:
    np.save(files / "cov.npy", np.repeat(np.diag([1e-6] * 3 + [1e-8] * 3)[None], 18, axis=0))
    extra = [str(files / e) if e == "cov.npy" else e for e in extra]
    code, out, err = _calibrate(files, capsys, *extra)
    assert code == 2 and out == "" and err.count("\n") == 1, err
    for flag in flags:
        assert flag in err, err
    assert "`" not in err, err  # no Python option left


def test_robust_auto_and_none(files: Path, capsys) -> None:
    """``--robust auto`` is the library's default (consensus and rejection), ``none`` the command's."""
    results = {}
    for robust in ("none", "auto"):
        code, out, err = _calibrate(files, capsys, "--robust", robust, "--json")
        assert code == 0, err
        results[robust] = json.loads(out)
    assert results["none"]["options"]["robust"] is None and results["auto"]["options"]["robust"] == "auto"
    # clean data: the robust default is the plain solve (docs/noise.md)
    np.testing.assert_allclose(results["auto"]["hand_eye"]["matrix"], results["none"]["hand_eye"]["matrix"],
                               atol=1e-12)


def test_verify_takes_the_stride(files: Path, capsys) -> None:
    out = files / "r.json"
    assert _calibrate(files, capsys, "-o", str(out))[0] == 0
    code, text, err = run(["verify", str(out), str(files / "robot.csv"), str(files / "camera.csv"), "--stride", "3",
                           "--json"], capsys)
    assert code == 0, err
    assert json.loads(text)["stations"] == 6
