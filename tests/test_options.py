"""The options checked once (gtsam_handeye.pipeline.options): every refused combination names both options
and what to pass instead, the command line shows the remedies as its flags, the table is in docs/options.md,
every option given is used, and the options object is what the front doors build."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np
import pytest

import gtsam_handeye as ghe
from gtsam_handeye import cli
from gtsam_handeye.paper import simulation as sim
from gtsam_handeye.paper.recordings import simulate_recording
from gtsam_handeye.pipeline.options import RULES, CalibrationOptions

DOCS = Path(__file__).resolve().parents[1] / "docs" / "options.md"
SIGMAS = (1e-3, 1e-3)


@pytest.fixture(scope="module")
def data():
    return sim.simulate(11, noise_model=1)


@pytest.fixture(scope="module")
def streams():
    return simulate_recording(0, duration=2.0, robot_rate=200.0, time_offset=0.05)


def _cov(n: int) -> np.ndarray:
    return np.repeat(np.diag([1e-6] * 3 + [1e-8] * 3)[None], n, axis=0)


#: One refused combination per rule: (rule's first option, the other option it names, keyword options,
#: whether it is a stream's).
EXAMPLES = {
    "noise='paper' with scale='estimate', formulation 'drift' or 'auto', or time_offset='estimate'":
        ("noise", "scale", {"scale": "estimate", "noise": "paper"}, False),
    "a robust kernel with scale='estimate', formulation 'drift' or 'auto', or time_offset='estimate'":
        ("robust", "formulation", {"formulation": "drift", "robust": "huber"}, False),
    "sigmas with scale='estimate', formulation 'drift' or 'auto', or time_offset='estimate'":
        ("sigmas", "formulation", {"formulation": "auto", "sigmas": SIGMAS}, False),
    "start_sigmas with a Gaussian noise model (any noise but 'paper')":
        ("start_sigmas", "noise", {"start_sigmas": SIGMAS}, False),
    "start_sigmas with sigmas": ("start_sigmas", "sigmas", {"noise": "paper", "sigmas": SIGMAS, "start_sigmas": SIGMAS},
                                 False),
    "sigmas with a noise model other than 'paper' or 'isotropic'":
        ("sigmas", "noise", {"noise": "anisotropic", "sigmas": SIGMAS}, False),
    "camera_covariances with scale='estimate', formulation 'drift' or 'auto', or stamped streams":
        ("camera_covariances", "scale", {"scale": "estimate", "camera_covariances": "cov"}, False),
    "noise='target' or 'sight' with formulation='AX=XB'":
        ("noise", "formulation", {"formulation": "AX=XB", "noise": "target"}, False),
    "camera_covariances with formulation='AX=XB'":
        ("camera_covariances", "formulation", {"formulation": "AX=XB", "camera_covariances": "cov"}, False),
    "camera_covariances with noise='paper'": ("camera_covariances", "noise", {"noise": "paper",
                                                                              "camera_covariances": "cov"}, False),
    "camera_covariances with sigmas": ("camera_covariances", "sigmas", {"noise": "isotropic", "sigmas": SIGMAS,
                                                                         "camera_covariances": "cov"}, False),
    "initial with scale='estimate', formulation 'drift' or 'auto', or time_offset='estimate'":
        ("initial", "formulation", {"formulation": "drift", "initial": "hand_eye"}, False),
    "a robot-world start initial=(hand_eye, robot_world) with formulation='AX=XB'":
        ("initial", "formulation", {"formulation": "AX=XB", "initial": "both"}, False),
    "pairs other than 'consecutive' with formulation='AX=ZB' and a metric camera":
        ("pairs", "formulation", {"pairs": "all"}, False),
    "time_offset='estimate' with formulation='AX=XB'": ("time_offset", "formulation", {"formulation": "AX=XB"}, True),
    "max_offset without time_offset='estimate'": ("max_offset", "time_offset", {"time_offset": 0.05, "max_offset": 0.3},
                                                  True),
}


def _refused(rule_text: str, data, streams) -> ValueError:
    first, other, kwargs, stream = EXAMPLES[rule_text]
    kwargs = dict(kwargs)
    if kwargs.get("camera_covariances") == "cov":
        kwargs["camera_covariances"] = _cov(len(data.base_T_tcp))
    if kwargs.get("initial") == "hand_eye":
        kwargs["initial"] = (data.tcp_T_cam, None)
    if kwargs.get("initial") == "both":
        kwargs["initial"] = (data.tcp_T_cam, data.base_T_target)
    with pytest.raises(ValueError) as caught:
        if stream:
            ghe.calibrate_streams(streams.robot_stamps, streams.base_T_tcp, streams.camera_stamps,
                                  streams.cam_T_target, **kwargs)
        else:
            ghe.calibrate(data.base_T_tcp, data.cam_T_target, **kwargs)
    return caught.value


def test_every_rule_has_an_example() -> None:
    assert sorted(EXAMPLES) == sorted(rule.refused for rule in RULES)


@pytest.mark.parametrize("rule", RULES, ids=lambda r: "-".join(r.options))
def test_every_refusal_names_both_options_and_a_remedy(rule, data, streams) -> None:
    first, other, _, _ = EXAMPLES[rule.refused]
    message = str(_refused(rule.refused, data, streams))
    assert first in message and other in message, message
    assert re.search(r"\b(pass|leave out|give)\b", message), message



@pytest.mark.parametrize("rule", RULES, ids=lambda r: "-".join(r.options))
def test_every_remedy_is_a_command_line_option(rule, data, streams) -> None:
    """The command line shows the remedies as its flags: every backticked option the file tool takes."""
    message = cli.cli_flags(str(_refused(rule.refused, data, streams)))
    for name in re.findall(r"`(\w+)=", message):
        assert name in ("sigmas", "start_sigmas", "initial"), message  # Python-only options: never from the CLI


def test_the_table_is_in_the_docs() -> None:
    text = DOCS.read_text()
    for rule in RULES:
        assert rule.refused in text, rule.refused


def test_options_are_checked_before_the_data(data) -> None:
    with pytest.raises(ValueError, match="pairs choose the motions of AX=XB"):
        ghe.calibrate(None, None, pairs="all")  # type: ignore[arg-type]


def test_the_options_object_is_what_the_keywords_build(data) -> None:
    options = CalibrationOptions(noise="paper", formulation="AX=XB")
    a = ghe.calibrate(data.base_T_tcp, data.cam_T_target, options=options)
    b = ghe.calibrate(data.base_T_tcp, data.cam_T_target, "AX=XB", noise="paper")
    np.testing.assert_array_equal(a.hand_eye.matrix(), b.hand_eye.matrix())
    c = ghe.calibrate(data.base_T_tcp, data.cam_T_target, "AX=ZB", options=options)  # keywords replace its own
    assert c.formulation == "AX=ZB" and c.noise_model == "paper"
    with pytest.raises(TypeError, match="calibrate\\(\\) got an unexpected keyword argument 'nois'"):
        ghe.calibrate(data.base_T_tcp, data.cam_T_target, nois="paper")  # type: ignore[call-arg]
    with pytest.raises(TypeError, match="options must be None or a CalibrationOptions"):
        ghe.calibrate(data.base_T_tcp, data.cam_T_target, options={"noise": "paper"})  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="calibrate_streams"):
        ghe.calibrate(data.base_T_tcp, data.cam_T_target, options=CalibrationOptions(time_offset=0.1))
    with pytest.raises(dataclasses.FrozenInstanceError):
        options.noise = "auto"  # type: ignore[misc]


def test_derived_settings() -> None:
    o = CalibrationOptions(setup="eye_to_hand", noise="paper")
    assert (o.camera_frame, o.metric, o.pipeline, o.kernel, o.rejects_outliers) == ("fixed", "paper", "standard",
                                                                                     None, False)
    o = CalibrationOptions(formulation="drift")
    assert (o.camera_frame, o.metric, o.pipeline, o.rejects_outliers) == ("mounted", "gaussian", "joint", True)
    assert CalibrationOptions(time_offset=0.05).pipeline == "joint"  # the stamps' jitter: a variance component
    assert CalibrationOptions(time_offset=0.05, noise="paper").pipeline == "standard"
    assert CalibrationOptions(robust="cauchy").kernel == "cauchy"
    assert o.keys.hand_eye != o.keys.robot_world


# ---- every option given is used


def test_start_sigmas_start_the_papers_weighting(data) -> None:
    plain = ghe.calibrate(data.base_T_tcp, data.cam_T_target, noise="paper")
    started = ghe.calibrate(data.base_T_tcp, data.cam_T_target, noise="paper", start_sigmas=(1.0, 0.01))
    first = started.weighting_history[0]
    assert (first.sigma_rot, first.sigma_tra) == (1.0, 0.01)
    assert (plain.weighting_history[0].sigma_rot, plain.weighting_history[0].sigma_tra) != (1.0, 0.01)


def test_sigmas_fix_the_isotropic_gaussian_model(data) -> None:
    r = ghe.calibrate(data.base_T_tcp, data.cam_T_target, noise="isotropic", sigmas=(2e-3, 5e-4))
    assert r.noise_model == "isotropic" and not r.sigmas_estimated
    assert r.noise_components == pytest.approx({"robot_tcp.rot": 2e-3 / np.sqrt(3), "robot_tcp.tra": 5e-4 / np.sqrt(3)})


def test_pairs_choose_the_motions(data) -> None:
    r = ghe.calibrate(data.base_T_tcp, data.cam_T_target, formulation="AX=XB", pairs="all")
    n = len(data.base_T_tcp)
    assert len(r.motion_pairs) == n * (n - 1) // 2


def test_max_offset_bounds_the_search(streams) -> None:
    with pytest.raises(ValueError, match="end of the searched range"):
        ghe.calibrate_streams(streams.robot_stamps, streams.base_T_tcp, streams.camera_stamps, streams.cam_T_target,
                              max_offset=0.02)


def test_the_nearly_one_axis_warning_is_given_once() -> None:
    """Seed 16 turns 3.3 deg RMS off one axis: warned (not refused), once, whichever pipeline calibrates
    (the scale's and "auto"'s first calibration used to add it again)."""
    rec = simulate_recording(16, duration=2.0, scale=2.0)
    B, C = rec.stations()
    for kwargs in ({}, {"scale": "estimate"}, {"scale": "estimate", "formulation": "auto"}):
        r = ghe.calibrate(B, C, **kwargs)
        assert sum("nearly all about one axis" in w for w in r.warnings) == 1, (kwargs, r.warnings)
