"""write_report(): one readable PNG per calibration, for every formulation / set-up, with outlier marks."""

from __future__ import annotations

from pathlib import Path

import matplotlib.image as mpimg
import matplotlib.pyplot as plt
import numpy as np
import pytest

import gtsam_handeye as ghe
from gtsam_handeye.files.report import DPI, FIGSIZE, write_report
from gtsam_handeye.paper.sample_data import load_sample
from helpers import eye_to_hand

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _check_png(path: Path) -> None:
    """A PNG of the report's pixel size, larger than 50 kB and not blank."""
    assert path.read_bytes()[:8] == PNG_MAGIC
    assert path.stat().st_size > 50_000
    image = mpimg.imread(path)
    assert image.shape[:2] == (round(FIGSIZE[1] * DPI), round(FIGSIZE[0] * DPI))
    assert float(np.std(image[..., :3])) > 0.05


@pytest.fixture(scope="module")
def sample():
    return load_sample()


@pytest.mark.parametrize("formulation", ["AX=ZB", "AX=XB"])
def test_eye_in_hand_report(sample, tmp_path: Path, formulation: str) -> None:
    result = ghe.calibrate(sample.base_T_tcp, sample.cam_T_target, formulation=formulation)
    figures = plt.get_fignums()
    path = tmp_path / "report.png"
    write_report(path, result, sample.base_T_tcp, sample.cam_T_target, title=f"sample {formulation}")
    _check_png(path)
    assert plt.get_fignums() == figures  # no pyplot figure left behind


def test_eye_to_hand_report(tmp_path: Path) -> None:
    d = eye_to_hand(1, noise_model=1)
    result = ghe.calibrate(d.base_T_tcp, d.cam_T_target, setup="eye_to_hand")
    path = tmp_path / "report.png"
    write_report(path, result, d.base_T_tcp, d.cam_T_target)
    _check_png(path)


def test_outlier_mask_is_drawn(sample, tmp_path: Path) -> None:
    result = ghe.calibrate(sample.base_T_tcp, sample.cam_T_target)
    mask = np.zeros(len(result.residuals), dtype=bool)
    mask[[4, 11]] = True
    plain, marked = tmp_path / "plain.png", tmp_path / "marked.png"
    write_report(plain, result, sample.base_T_tcp, sample.cam_T_target, outliers=np.zeros_like(mask))
    write_report(marked, result, sample.base_T_tcp, sample.cam_T_target, outliers=mask)
    _check_png(marked)
    red = [_red_pixels(mpimg.imread(p)) for p in (plain, marked)]
    assert red[1] > red[0] + 500  # the two red bars and their labels


def _red_pixels(image: np.ndarray) -> int:
    return int(np.sum((image[..., 0] > 0.9) & (image[..., 1] < 0.1) & (image[..., 2] < 0.1)))


def test_outlier_mask_of_wrong_length_is_refused(sample, tmp_path: Path) -> None:
    result = ghe.calibrate(sample.base_T_tcp, sample.cam_T_target)
    with pytest.raises(ValueError, match="one entry per residual row"):
        write_report(tmp_path / "r.png", result, sample.base_T_tcp, sample.cam_T_target, outliers=np.ones(3, bool))
