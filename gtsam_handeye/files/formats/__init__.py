"""One module per pose file format; :mod:`gtsam_handeye.files.registry` maps names and extensions to them.

:mod:`.csv_poses` (CSV: quaternion xyzw / wxyz or rotation vector), :mod:`.tum` (TUM trajectories),
:mod:`.matrices` (JSON / YAML / NPY 4x4 matrices), :mod:`.matrices_txt` (4x4 matrices as text, told from
TUM by content), :mod:`.visp` (ViSP pose files, one per station).
Each has ``read_*(path, divisor) -> PoseTable`` and ``encode_*(poses, stamps) -> bytes`` (ViSP:
:func:`~.visp.write_visp`). :mod:`.covariances` holds the camera covariance files (one 6x6 per camera
pose), mapped by :mod:`gtsam_handeye.files.covariances`.
"""
