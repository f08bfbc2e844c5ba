"""Official AprilTag images (tag36h11 and friends) and a textured tag plane for the renderer.

The bit patterns come from OpenCV's built-in AprilTag dictionaries (``cv2.aruco``), which hold
the same code words as the AprilTag library but draw them rotated by 180 degrees: in the
OpenCV 5.1 build used here ``cv2.aruco.generateImageMarker`` puts the official top-left data
bit at the bottom-right. :func:`tag_bits` undoes that rotation, so images made here are the
official layout (as ``apriltag-imgs`` / ``tag36_11_00000.png`` print them) and the tag frame
that pupil-apriltags reports for them is the one in ``docs/conventions.md``:
origin at the tag centre, x right, y down (the tag as printed, seen from the front), z into
the tag. ``tests/test_tags.py`` checks this end to end (code word of id 0, and a tag rendered
at a known pose detected back at that pose).

Sizes follow AprilTag's definition: ``size_m`` is the edge length of the black square
(8 of the 10 bits across a tag36h11 image); the white border outside it is one bit wide.
"""

from __future__ import annotations

from functools import cache

import numpy as np
from numpy.typing import NDArray

from vtbench.errors import VtbenchError
from vtbench.render.mesh import TexturedMesh

# family -> (cv2.aruco dictionary name, data bits per side, number of valid ids)
FAMILIES: dict[str, tuple[str, int, int]] = {
    "tag36h11": ("DICT_APRILTAG_36h11", 6, 587),
    "tag25h9": ("DICT_APRILTAG_25h9", 5, 35),
    "tag16h5": ("DICT_APRILTAG_16h5", 4, 30),
}


def _family(family: str) -> tuple[str, int, int]:
    if family not in FAMILIES:
        raise VtbenchError(f"tag family {family!r} is not supported; use one of {', '.join(FAMILIES)}")
    return FAMILIES[family]


def bits_per_side(family: str = "tag36h11") -> int:
    """Bits across the full tag image: data bits + black border (2) + white border (2)."""
    return _family(family)[1] + 4


@cache
def _dictionary_bytes(family: str) -> NDArray[np.uint8]:
    import cv2

    name, _, _ = _family(family)
    return np.array(cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name)).bytesList)


def tag_bits(tag_id: int, family: str = "tag36h11") -> NDArray[np.uint8]:
    """Data bits (n, n) of tag ``tag_id`` in the official layout, row 0 at the top of the
    printed tag, 1 = white. (The black and white borders are not included.)"""
    import cv2

    _, n, count = _family(family)
    if not isinstance(tag_id, (int, np.integer)) or not 0 <= int(tag_id) < count:
        raise VtbenchError(f"tag id {tag_id!r} is outside {family}'s ids 0..{count - 1}")
    raw = _dictionary_bytes(family)[int(tag_id) : int(tag_id) + 1]
    bits = cv2.aruco.Dictionary.getBitsFromByteList(raw, n)
    # cv2.aruco's AprilTag dictionaries are the official layout rotated by 180 degrees.
    return np.ascontiguousarray(np.rot90(bits, 2)).astype(np.uint8)


def tag_image(
    tag_id: int, *, family: str = "tag36h11", pixels_per_bit: int = 10, bgr: bool = False
) -> NDArray[np.uint8]:
    """The official tag image including its one-bit white border.

    Returns ``(H, W)`` grey uint8 (0 black, 255 white), or ``(H, W, 3)`` BGR with ``bgr=True``;
    ``H = W = bits_per_side(family) * pixels_per_bit`` (100 px for tag36h11 at 10 px/bit).
    """
    if int(pixels_per_bit) < 1:
        raise VtbenchError(f"pixels_per_bit must be >= 1, got {pixels_per_bit}")
    bits = tag_bits(tag_id, family)
    n = bits.shape[0]
    grid = np.full((n + 4, n + 4), 255, np.uint8)  # white border
    grid[1:-1, 1:-1] = 0  # black border
    grid[2:-2, 2:-2] = bits * 255
    img = np.kron(grid, np.ones((int(pixels_per_bit), int(pixels_per_bit)), np.uint8))
    if bgr:
        img = np.repeat(img[:, :, None], 3, axis=2)
    return np.ascontiguousarray(img)


def tag_corners(size_m: float) -> NDArray[np.float64]:
    """(4, 3) corners of the black square in the tag frame, in pupil-apriltags' order
    (counter-clockwise as seen from the front, from the bottom-left): bottom-left,
    bottom-right, top-right, top-left, with y down, z = 0."""
    h = 0.5 * float(size_m)
    return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])


def tag_mesh(
    tag_id: int,
    size_m: float,
    *,
    family: str = "tag36h11",
    pixels_per_bit: int = 96,
    thickness_m: float = 0.0,
) -> TexturedMesh:
    """A square textured plane showing tag ``tag_id`` in the tag frame.

    The black square has edge ``size_m`` (so the whole printed square, with its white border,
    is ``size_m * bits_per_side / (bits_per_side - 2)``), centred at the origin in the plane
    z = 0, its printed face toward -z (the viewer side of pupil-apriltags' tag frame: x right,
    y down, z into the tag). A body placed at ``T_cam_tag`` therefore renders the tag exactly
    as pupil-apriltags reports ``T_cam_tag``. With ``thickness_m > 0`` the plane becomes a slab
    extending from z = 0 to z = thickness (behind the face; sides and back are white), which
    avoids coplanar surfaces when the tag is stuck on a body.

    UVs follow the OBJ/OpenGL convention (u = 0 and u = 1 are the outer edges of the texture).
    A renderer that maps u to ``u * (W - 1)`` (texel centre to texel centre, as
    ``vtbench.render.raycast`` does) enlarges the pattern by ``W / (W - 1)``, which biases the
    tag's depth by the same ratio: the default 96 px per bit (960 px texture) keeps that at
    0.1 % (0.7 mm at 0.7 m) instead of 0.6 % with 16 px per bit.
    """
    if not float(size_m) > 0:
        raise VtbenchError(f"tag {tag_id}: size_m must be > 0 (metres), got {size_m}")
    if float(thickness_m) < 0:
        raise VtbenchError(f"tag thickness must be >= 0 m, got {thickness_m}")
    img = tag_image(tag_id, family=family, pixels_per_bit=pixels_per_bit, bgr=True)
    nb = bits_per_side(family)
    h = 0.5 * float(size_m) * nb / (nb - 2)  # half edge of the printed square incl. white border
    # front face: vertices TL, TR, BR, BL (y down); outward normal -z (toward the viewer)
    v = [[-h, -h, 0.0], [h, -h, 0.0], [h, h, 0.0], [-h, h, 0.0]]

    def uv_of(p: list[float]) -> list[float]:
        # u right, v up (OBJ): image top (y = -h) is v = 1
        return [(p[0] + h) / (2 * h), (h - p[1]) / (2 * h)]

    faces = [[0, 3, 2], [0, 2, 1]]
    uvs = [[uv_of(v[i]) for i in f] for f in faces]
    if thickness_m > 0:
        d = float(thickness_m)
        v += [[x, y, d] for x, y, _ in v[:4]]  # 4..7 back face
        white = [0.5 / img.shape[1], 1 - 0.5 / img.shape[0]]  # a texel inside the white border
        back = [[4, 5, 6], [4, 6, 7]]  # normal +z
        sides = []
        for a in range(4):
            b = (a + 1) % 4
            sides += [[a, b, b + 4], [a, b + 4, a + 4]]
        # orient side faces outward (away from the tag axis)
        for f in sides:
            p = np.array([v[i] for i in f])
            nrm = np.cross(p[1] - p[0], p[2] - p[0])
            if np.dot(nrm, p.mean(axis=0) * [1, 1, 0]) < 0:
                f[1], f[2] = f[2], f[1]
        for f in back + sides:
            faces.append(f)
            uvs.append([white, white, white])
    return TexturedMesh(
        vertices=np.array(v, dtype=np.float64),
        faces=np.array(faces, dtype=np.int32),
        uv=np.array(uvs, dtype=np.float32),
        texture=img,
    )
