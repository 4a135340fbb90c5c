"""The package's layers: the core loads only gtsam and numpy; files/ and paper/ do not know each other."""

from __future__ import annotations

import subprocess
import sys

import pytest

HEAVY = ("matplotlib", "yaml", "scipy", "cv2")


def _loaded_after(statement: str) -> set[str]:
    code = f"import sys; {statement}; print(' '.join(sorted(sys.modules)))"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120)
    return set(done.stdout.split())


def test_core_import_loads_only_gtsam_and_numpy() -> None:
    loaded = _loaded_after("import gtsam_handeye")
    assert not {m for m in loaded if m.split(".")[0] in HEAVY}
    assert not {m for m in loaded if m.startswith(("gtsam_handeye.files", "gtsam_handeye.paper", "gtsam_handeye.cli"))}


@pytest.mark.parametrize(("package", "other"), [("files", "paper"), ("paper", "files")])
def test_subpackages_do_not_import_each_other(package: str, other: str) -> None:
    modules = {
        "files": "gtsam_handeye.files, gtsam_handeye.files.session, gtsam_handeye.files.report",
        "paper": "gtsam_handeye.paper, gtsam_handeye.paper.montecarlo, gtsam_handeye.paper.reproduction, "
                 "gtsam_handeye.paper.opencv",
    }[package]
    loaded = _loaded_after(f"import {modules}")
    assert not {m for m in loaded if m.startswith(f"gtsam_handeye.{other}")}
    assert "gtsam_handeye.cli" not in loaded


def test_version_comes_from_the_package_metadata() -> None:
    from importlib import metadata

    import gtsam_handeye

    assert gtsam_handeye.__version__ == metadata.version("gtsam-handeye")
