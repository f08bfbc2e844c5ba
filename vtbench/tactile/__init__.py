"""Tactile pose estimation (paper section 2.2): contacts (eq. 9), signed-distance backends,
the measurement model (eqs. 2-5) and the bootstrap particle filter (Algorithm 1).

Entry point: :func:`vtbench.tactile.estimator.run_tactile`. See ``docs/tactile.md``.
"""

from vtbench.tactile.params import TactileParams

__all__ = ["TactileParams", "run_tactile", "run_tactile_stream", "make_sdf"]


def __getattr__(name: str):  # lazy: keep `import vtbench.tactile` light
    if name in ("run_tactile", "run_tactile_stream"):
        from vtbench.tactile import estimator  # numba; cycle via estimator

        return getattr(estimator, name)
    if name == "make_sdf":
        from vtbench.tactile.sdf import make_sdf  # numba: package stays light

        return make_sdf
    raise AttributeError(name)
