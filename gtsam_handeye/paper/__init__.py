"""The reproduction of Strobl & Hirzinger, "Optimal hand-eye calibration" (IEEE/RSJ IROS 2006), Secs. IV-V.

Modules (import them directly; this package imports none of them, so it loads neither matplotlib nor
OpenCV)::

    simulation    the paper's synthetic eye-in-hand data (Sec. IV) and its two noise models
    sample_data   the small sample shipped in ``gtsam_handeye/data`` (``load_sample``, ``make_sample``)
    methods       the paper's seven methods behind one registry (``METHODS`` of ``Method``), by family:
                  ``metric`` (SE, se), ``linear`` (LI, li, dq), ``horaud_dornaika`` (FN, nl), and
                  ``common`` (``Method``, ``MethodResult``, input checks, the numpy Levenberg-Marquardt)
    opencv        OpenCV's seven solvers as ``Method`` entries (``OPENCV_METHODS``; cv2 imported on use)
    montecarlo    the Monte Carlo comparison of every method on the same data
    reproduction  ``run_paper``: Figs. 2-6 and Table I, as PNG, CSV and JSON (``gtsam-handeye paper``)
    plots         the figures (matplotlib imported on use)
    geometries    the noise benchmark's truth: noise-free stations (``Truth``), the paper's and a cap geometry
    noise_cases   realistic noise beyond the paper's (exactly Gaussian robot and camera errors, heavy tails,
                  planar-target flips, gross poses) on those stations (``benchmarks/bench_noise.py``)
    crb           the Cramer-Rao bound under that noise (loop residuals, their covariances), its oracle ML
                  estimator and the error measures ``tangent_error`` and ``nees``

Frames and letters: ``docs/frames.md`` (and :mod:`gtsam_handeye.paper.methods` for how the paper's
letters map onto the package's). This package uses the core of :mod:`gtsam_handeye` only, never its
file formats or command line.
"""
