"""The ReFlex TakkTile hand model: kinematics, tactile sensor frames, collision and render shapes."""

from vtbench.hand.reflex import (
    LINKS,
    HandGeometry,
    HandState,
    ReflexHand,
    SensorFrames,
    finger_link_index,
    hand_state_from_stream,
    interpolate_states,
    sensor_index,
)

__all__ = [
    "LINKS",
    "HandGeometry",
    "HandState",
    "ReflexHand",
    "SensorFrames",
    "finger_link_index",
    "hand_state_from_stream",
    "interpolate_states",
    "sensor_index",
]
