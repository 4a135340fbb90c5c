"""The Monte Carlo runner: every method on the same data, the sweep, workers, determinism."""

from __future__ import annotations

import numpy as np
import pytest

from gtsam_handeye.paper import methods, montecarlo


def test_sweep_is_log_spaced_around_the_papers_ratio() -> None:
    r = montecarlo.ratio_sweep(21)
    assert len(r) == 21 and r[10] == pytest.approx(montecarlo.PAPER_RATIO)
    np.testing.assert_allclose(np.diff(np.log10(r)), 0.2)
    assert len(montecarlo.ratio_sweep(0)) == 0


def test_runner_rows_workers_and_determinism() -> None:
    ratios = montecarlo.ratio_sweep(3)
    kwargs = {"trials": 2, "noise_models": (1,), "ratios": ratios, "progress": None}
    rows = montecarlo.run_monte_carlo(workers=2, **kwargs)
    weighted = [name for name, method in methods.METHODS.items() if method.weighted]
    per_trial = len(methods.METHODS) + len(weighted) * len(ratios)
    assert len(rows) == 2 * per_trial
    serial = montecarlo.run_monte_carlo(workers=1, **kwargs)
    assert rows == serial  # same seeds, same data, same answers in any process
    for r in rows:
        assert r["x_rot_deg"] < 2.0 and r["x_tra_mm"] < 50.0  # every method is sane on the paper's noise
    summary = montecarlo.summarize(rows)
    assert len(summary) == per_trial and all(s["trials"] == 2 for s in summary)
