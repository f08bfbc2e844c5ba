"""The rig's object tag: on the largest flat region of a face the camera sees, never across a
rim or an edge; refused when no face is flat enough."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from vtbench.errors import VtbenchError
from vtbench.sim.rig import TAG_LIFT_M, object_top_tag, resting_pose, tag_outline_m

CAM = np.array([0.06, -0.55, 0.50])  # the scenarios' default camera eye (world)


def _rest(tm):
    return resting_pose(np.asarray(tm.vertices), np.zeros(2), np.zeros(3))


def _footprint(T_object_tag, size_m):
    """Corners (4, 3) of the printed square (object frame)."""
    h = tag_outline_m(size_m) / 2
    c = np.array([[-h, -h, 0], [h, -h, 0], [h, h, 0], [-h, h, 0]], float)
    return c @ T_object_tag[:3, :3].T + T_object_tag[:3, 3]


def test_box_tag_at_the_top_centre():
    tm = trimesh.creation.box([0.06, 0.158, 0.21])
    T = object_top_tag(tm, _rest(tm), 0.036, cam_world=CAM)
    np.testing.assert_allclose(T[:3, 2], [0, 0, -1], atol=1e-9)  # z into the object
    np.testing.assert_allclose(T[:3, 3], [0, 0, 0.105 + TAG_LIFT_M], atol=1e-6)


def _rimmed_can(R=0.035, H=0.08, rim_w=0.003, rim_h=0.003):
    body = trimesh.creation.cylinder(radius=R, height=H, sections=96)
    rim = trimesh.creation.annulus(r_min=R - rim_w, r_max=R, height=rim_h, sections=96)
    rim.apply_translation([0, 0, H / 2 + rim_h / 2])
    return trimesh.util.concatenate([body, rim]), R - rim_w


def test_can_tag_inside_the_rim_and_refused_when_it_cannot_fit():
    tm, inner = _rimmed_can()
    T = object_top_tag(tm, _rest(tm), 0.030, cam_world=CAM)
    corners = _footprint(T, 0.030)
    assert np.all(np.hypot(corners[:, 0], corners[:, 1]) < inner)  # never across the rim
    np.testing.assert_allclose(corners[:, 2], 0.04 + TAG_LIFT_M, atol=1e-6)  # on the lid, not the rim
    # 5 cm printed square: its half-diagonal (3.5 cm) crosses the 3.2 cm rim; the side is curved
    with pytest.raises(VtbenchError, match="flat enough for the 4.0 cm object tag.*largest flat square"):
        object_top_tag(tm, _rest(tm), 0.040, cam_world=CAM)


def test_step_on_the_top_moves_the_tag_off_it():
    base = trimesh.creation.box([0.10, 0.20, 0.10])
    step = trimesh.creation.box([0.10, 0.08, 0.01])
    step.apply_translation([0, 0.06, 0.055])  # a raised block on one end of the top
    tm = trimesh.util.concatenate([base, step])
    T = object_top_tag(tm, _rest(tm), 0.036, cam_world=CAM)
    corners = _footprint(T, 0.036)
    heights = corners[:, 2] - TAG_LIFT_M
    # the whole printed square on one level: the lower free part of the top (y < 0.02)
    assert np.all(corners[:, 1] < 0.02) and np.allclose(heights, heights[0], atol=1e-6)
