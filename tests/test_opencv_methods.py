"""Tests of the OpenCV baseline wrappers (gtsam_handeye.paper.opencv): frame conventions and signature.

OpenCV is in the ``test`` extra, so :func:`test_available` fails (rather than everything being skipped
silently) when it is missing; the tests that call OpenCV are then skipped, and the ones that check the
module's behaviour without OpenCV still run.

Frames: ``a_T_b`` is the pose of b in a (metres, radians); the truth is ``tcp_T_cam`` and ``base_T_target``.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from gtsam_handeye.geometry.poses import pose_difference
from gtsam_handeye.paper import opencv as opencv_methods
from gtsam_handeye.paper import simulation
from gtsam_handeye.paper.methods import MethodResult
from gtsam_handeye.paper.opencv import OPENCV_METHODS

SEEDS = (0, 1, 2)
NAMES = list(OPENCV_METHODS)
#: Exact data: both transformations to this [rad] and [m].
EXACT_TOL = 1e-7

needs_cv2 = pytest.mark.skipif(not opencv_methods.available(), reason="OpenCV not installed (see test_available)")


def test_available() -> None:
    assert opencv_methods.available(), "OpenCV is missing: pip install -e '.[test]' (opencv-python-headless)"


def test_registry() -> None:
    assert NAMES == ["cv_TSAI", "cv_PARK", "cv_HORAUD", "cv_ANDREFF", "cv_DANIILIDIS", "cv_SHAH", "cv_LI"]
    formulation = {name: method.formulation for name, method in OPENCV_METHODS.items()}
    assert formulation == {name: "AX=ZB" if name in ("cv_SHAH", "cv_LI") else "AX=XB" for name in NAMES}
    assert all(OPENCV_METHODS[name].function.__name__ == name for name in NAMES)


@needs_cv2
@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("name", NAMES)
def test_recovers_truth_on_exact_data(name: str, seed: int) -> None:
    d = simulation.simulate(seed, 0)
    result = OPENCV_METHODS[name](d.base_T_tcp, d.cam_T_target)
    assert isinstance(result, MethodResult)
    assert result.ratio is None
    for estimate, truth in ((result.tcp_T_cam, d.tcp_T_cam), (result.base_T_target, d.base_T_target)):
        assert estimate.shape == (4, 4)
        np.testing.assert_allclose(estimate[3], [0.0, 0.0, 0.0, 1.0])
        rot, tra = pose_difference(estimate, truth)
        assert rot < EXACT_TOL and tra < EXACT_TOL, (name, seed, rot, tra)


@needs_cv2
def test_check_conventions() -> None:
    worst = opencv_methods.check_conventions()
    assert 0.0 <= worst < EXACT_TOL


def test_check_conventions_catches_a_wrong_convention() -> None:
    def inverted(base_T_tcp: np.ndarray, cam_T_target: np.ndarray, ratio: None = None) -> MethodResult:
        d = simulation.simulate(0, 0)
        return MethodResult(np.linalg.inv(d.tcp_T_cam), None, None)

    with pytest.raises(RuntimeError, match="bad_method tcp_T_cam on noise-free seed 0"):
        opencv_methods.check_conventions((0,), {"bad_method": inverted})
    with pytest.raises(AssertionError):
        opencv_methods.check_conventions((0,), {"bad_method": inverted})


@pytest.mark.parametrize("name", NAMES)
def test_ratio_rejected(name: str) -> None:
    d = simulation.simulate(0, 0)
    with pytest.raises(ValueError, match="ratio"):
        OPENCV_METHODS[name](d.base_T_tcp, d.cam_T_target, ratio=0.1)


@needs_cv2
@pytest.mark.parametrize("name", NAMES)
def test_inputs_not_modified(name: str) -> None:
    d = simulation.simulate(1, 1)
    base_T_tcp, cam_T_target = d.base_T_tcp.copy(), d.cam_T_target.copy()
    OPENCV_METHODS[name](d.base_T_tcp, d.cam_T_target)
    np.testing.assert_array_equal(d.base_T_tcp, base_T_tcp)
    np.testing.assert_array_equal(d.cam_T_target, cam_T_target)
    for T in (base_T_tcp, cam_T_target):  # read-only inputs work too
        T.setflags(write=False)
    OPENCV_METHODS[name](base_T_tcp, cam_T_target)


def test_bad_input_rejected() -> None:
    d = simulation.simulate(0, 0)
    with pytest.raises(ValueError):
        OPENCV_METHODS["cv_TSAI"](d.base_T_tcp[:2], d.cam_T_target[:2])
    with pytest.raises(ValueError):
        OPENCV_METHODS["cv_SHAH"](d.base_T_tcp, d.cam_T_target[:-1])


def test_without_opencv(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "cv2", None)  # makes ``import cv2`` raise ImportError
    assert not opencv_methods.available()
    d = simulation.simulate(0, 0)
    with pytest.raises(ImportError, match="opencv-python-headless"):
        OPENCV_METHODS["cv_PARK"](d.base_T_tcp, d.cam_T_target)


def test_package_imports_without_opencv() -> None:
    code = ("import sys; sys.modules['cv2'] = None; import gtsam_handeye, gtsam_handeye.paper.opencv as m; "
            "assert not m.available() and len(m.OPENCV_METHODS) == 7")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)
