"""A pupil-apriltags detector that is safe to destroy.

pupil-apriltags 1.0.4's ``Detector.__del__`` frees the tag families *before* calling
``apriltag_detector_destroy``, which then runs ``apriltag_detector_clear_families`` ->
``quick_decode_uninit`` and writes into the freed family (an 8-byte use-after-free write, seen
with valgrind; it corrupts the heap and later aborts with ``malloc(): mismatching
next->prev_size``). :class:`AprilTagDetector` detaches the families from the detector first,
while they are still alive, so the library's destroy order becomes harmless. Use it instead
of ``pupil_apriltags.Detector`` everywhere in vtbench.
"""

from __future__ import annotations

from typing import Any


def AprilTagDetector(**kwargs: Any):  # -> pupil_apriltags.Detector
    """``pupil_apriltags.Detector(**kwargs)`` with a safe destructor."""
    import pupil_apriltags

    cls = _safe_class(pupil_apriltags.Detector)
    return cls(**kwargs)


_CLASSES: dict[type, type] = {}


def _safe_class(base: type) -> type:
    if base not in _CLASSES:

        class _SafeDetector(base):
            def __del__(self) -> None:
                ptr = getattr(self, "tag_detector_ptr", None)
                if ptr is not None and getattr(self, "tag_families", None):
                    self.libc.apriltag_detector_clear_families.restype = None
                    self.libc.apriltag_detector_clear_families(ptr)
                super().__del__()

        _CLASSES[base] = _SafeDetector
    return _CLASSES[base]
