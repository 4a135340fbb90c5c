"""Regenerate the sample pose files shipped in ``gtsam_handeye/data/samples`` from the package's sample.

    python scripts/make_sample_files.py

Writes :func:`gtsam_handeye.paper.sample_data.load_sample` in every input format with
:func:`gtsam_handeye.files.samples.write_sample_files` (overwriting the shipped copies);
``tests/test_io.py::test_shipped_samples_are_current`` checks that they are current.
"""

from __future__ import annotations

from pathlib import Path

from gtsam_handeye.files.samples import write_sample_files
from gtsam_handeye.paper.sample_data import load_sample

TARGET = Path(__file__).resolve().parents[1] / "gtsam_handeye" / "data" / "samples"


def main() -> None:
    """Write the sample files into :data:`TARGET` and say how many."""
    TARGET.mkdir(parents=True, exist_ok=True)
    sample = load_sample()
    files = write_sample_files(TARGET, sample.base_T_tcp, sample.cam_T_target, force=True)
    print(f"wrote {len(files)} files to {TARGET}")


if __name__ == "__main__":
    main()
