"""The vision estimator (paper section 2.1, after SimTrack; RGB only).

- :mod:`vtbench.vision.params`: :class:`VisionParams`, every setting with its default;
- :mod:`vtbench.vision.features`: the object's SIFT feature model (rendered views, cached);
- :mod:`vtbench.vision.detector`: SIFT + FLANN + RANSAC PnP detection, no prior pose needed;
- :mod:`vtbench.vision.tracker`: model-based optical-flow tracking with hand-occlusion masks;
- :mod:`vtbench.vision.estimator`: ``run_vision(trial, obj, ...) -> EstimateTrack``.

Heavy libraries (cv2, open3d) are imported inside the functions that use them.
"""

from vtbench.vision.params import VisionParams

__all__ = ["VisionParams", "run_vision", "run_frames", "camera_poses"]


def __getattr__(name: str):  # lazy: the estimator imports the renderer
    if name in ("run_vision", "run_frames", "camera_poses"):
        from vtbench.vision import estimator  # cv2; cycle via estimator

        return getattr(estimator, name)
    raise AttributeError(name)
