"""The paper reproduction: ``gtsam-handeye paper`` writes its figures, tables and JSON; the claims hold."""

from __future__ import annotations

import json
from typing import Any

import pytest

from gtsam_handeye import cli
from gtsam_handeye.paper import methods
from gtsam_handeye.paper import reproduction as paper


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    code = cli.main(["paper", "--trials", "3", "--ratios", "3", "--out", str(out), "--seed", "5", "--workers", "2",
                     "-q"])
    assert code == 0
    return out, json.loads((out / "paper.json").read_text())


def test_writes_every_figure_and_table(small_run) -> None:
    out, _ = small_run
    for name in ("fig2_weighting.png", "fig3_parameters_nm1.png", "fig4_parameters_nm2.png", "fig5_metrics_nm1.png",
                 "fig6_metrics_nm2.png"):
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    assert (out / "table1.csv").read_text().startswith("method,stations,sigma_theta_deg,sigma_t_mm")
    assert len((out / "summary.csv").read_text().splitlines()) > 1


def test_json_schema(small_run) -> None:
    _, report = small_run
    for nm in ("noise_model_1", "noise_model_2"):
        entries = report[nm]
        assert set(methods.METHODS) <= set(entries)
        for name, e in entries.items():
            assert set(e["tcp_T_cam"]) == {"rot_std_deg", "tra_std_mm"}
            assert e["base_T_target"] is None or set(e["base_T_target"]) == {"rot_std_deg", "tra_std_mm"}
            assert "ratio" in e
            if name in methods.METHODS and methods.METHODS[name].weighted:
                assert len(e["sweep"]) == 3 and e["best_sweep"]["ratio"] in [s["ratio"] for s in e["sweep"]]
    expected = {(m, n) for m in methods.METHODS for n in (10, 37)}
    assert {(r["method"], r["stations"]) for r in report["table_1"]} >= expected
    assert report["config"]["trials"] == 3 and len(report["config"]["ratios"]) == 3
    assert all(isinstance(v, bool) for v in report["checks"].values())


def test_ratios_zero_skips_sweeps(tmp_path) -> None:
    report = paper.run_paper(trials=1, ratios=0, out=tmp_path, workers=1, opencv=False, progress=None,
                             log=lambda _m: None)
    assert all("sweep" not in e for e in report["noise_model_1"].values())
    assert set(report["noise_model_1"]) == set(methods.METHODS)


def _entries(champion_std: float, champion_rounds: int, sweep_best: float | None) -> dict[str, Any]:
    """A made-up noise-model entry: the champion and one other method, each std in deg and mm alike."""
    champion: dict[str, Any] = {"tcp_T_cam": {"rot_std_deg": champion_std, "tra_std_mm": champion_std},
                                "rounds_max": champion_rounds}
    if sweep_best is not None:
        champion["sweep"] = [{"tcp_T_cam": {"rot_std_deg": sweep_best, "tra_std_mm": sweep_best}}]
    return {"champion": champion, "other": {"tcp_T_cam": {"rot_std_deg": 1.0, "tra_std_mm": 1.0}}}


@pytest.mark.parametrize(("std", "rounds", "sweep_best", "held"), [
    (0.9, 5, 0.9, True),  # lowest std, 5 rounds, at the sweep's best
    (1.1, 5, None, False),  # another method has a lower std
    (0.9, 6, None, False),  # more than 5 rounds
    (0.9, 5, 0.85, False),  # more than 5 % above the sweep's best (0.9 > 1.05 * 0.85)
])
def test_checks_judge_the_claims(std: float, rounds: int, sweep_best: float | None, held: bool) -> None:
    """The claims' code (30 trials of it: benchmarks/bench_statistics.py) on made-up reports."""
    report = {}
    for nm, champion in (("noise_model_1", "SE"), ("noise_model_2", "se")):
        entries = _entries(std, rounds, sweep_best)
        report[nm] = {champion: entries["champion"], "LI": entries["other"]}
    verdicts = paper.checks(report)
    assert len(verdicts) == 2 * (4 if sweep_best is not None else 2)
    assert all(v is not None for v in verdicts.values())
    assert all(verdicts.values()) is held
    no_rounds = {nm: {k: {**e, "rounds_max": None} for k, e in report[nm].items()} for nm in report}
    assert None in paper.checks(no_rounds).values()  # no data to judge the rounds by


def test_weighting_curves_converge_from_any_start() -> None:
    curves = paper.weighting_curves(seed=1)
    for panel in curves.values():
        finals = [c[-1] for c in panel.values()]
        assert max(finals) / min(finals) < 1.01  # same fixed point from four decades of start ratios
        assert all(len(c) <= 7 for c in panel.values())  # <= 5 re-weighting rounds + start + final solve
