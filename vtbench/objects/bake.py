"""Colours stored per vertex or per face (PLY scans, BOP's vertex-coloured models) baked into a
texture atlas, so that every model reaches the renderer and the feature model as a
:class:`vtbench.render.mesh.TexturedMesh`.

Each face gets its own square cell of ``cell_px`` pixels in the atlas. Its three corners are
mapped to three pixel centres of the cell (right angle at the cell's first pixel, one
``margin_px`` in from its edges) and every pixel of the cell takes the colour interpolated
barycentrically at its centre, extrapolated linearly beyond the triangle and clipped to 0-255.
Inside the triangle a bilinear lookup therefore returns exactly the barycentric interpolation of
the corner colours (the colour a vertex-coloured rasteriser shows), and lookups near an edge never
reach a neighbouring cell.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

CELL_PX = 6  # cell side: the triangle's legs span CELL_PX - 2 * MARGIN_PX - 1 pixel centres
MARGIN_PX = 1


def bake_corner_colors(corner_rgb: NDArray[np.floating], cell_px: int = CELL_PX, margin_px: int = MARGIN_PX
                       ) -> tuple[NDArray[np.float32], NDArray[np.uint8]]:
    """Bake per-corner colours into an atlas.

    ``corner_rgb`` (F, 3, 3): the RGB colour (0-255) of each face's three corners (a vertex
    colour repeated at every face using the vertex, or a face colour at all three corners).
    Returns (uv (F, 3, 2) float32 in the OBJ convention of ``TexturedMesh``, texture (H, W, 3)
    uint8 BGR).
    """
    c = np.asarray(corner_rgb, dtype=np.float64)
    if c.ndim != 3 or c.shape[1:] != (3, 3):
        raise ValueError(f"corner colours (F, 3, 3) expected, got {c.shape}")
    F = c.shape[0]
    leg = cell_px - 2 * margin_px - 1  # pixels between the right-angle corner and the others
    if leg < 1:
        raise ValueError(f"cell_px {cell_px} leaves no room inside a margin of {margin_px}")
    cols = max(1, math.ceil(math.sqrt(F)))
    rows = max(1, math.ceil(F / cols))
    W, H = cols * cell_px, rows * cell_px
    k = np.arange(F)
    ox = (k % cols) * cell_px + margin_px  # pixel of each face's right-angle corner
    oy = (k // cols) * cell_px + margin_px
    # corners 0, 1, 2 at pixels (ox, oy), (ox + leg, oy), (ox, oy + leg)
    px = np.stack([ox, ox + leg, ox], axis=1).astype(np.float64)
    py = np.stack([oy, oy, oy + leg], axis=1).astype(np.float64)
    uv = np.empty((F, 3, 2), np.float32)
    uv[..., 0] = (px + 0.5) / W
    uv[..., 1] = 1.0 - (py + 0.5) / H
    # every pixel of every cell: barycentric coordinates from its offset to the right-angle corner
    d = np.arange(cell_px, dtype=np.float64) - margin_px
    b1 = np.broadcast_to(d[None, :] / leg, (cell_px, cell_px))  # along x -> corner 1
    b2 = np.broadcast_to(d[:, None] / leg, (cell_px, cell_px))  # along y -> corner 2
    b0 = 1.0 - b1 - b2
    cells = (b0[None, :, :, None] * c[:, 0, None, None, :] + b1[None, :, :, None] * c[:, 1, None, None, :]
             + b2[None, :, :, None] * c[:, 2, None, None, :])  # (F, cell, cell, 3) RGB
    tex = np.zeros((rows * cols, cell_px, cell_px, 3), np.uint8)
    tex[:F] = np.clip(np.rint(cells), 0, 255).astype(np.uint8)
    atlas = tex.reshape(rows, cols, cell_px, cell_px, 3).transpose(0, 2, 1, 3, 4).reshape(H, W, 3)
    return uv, np.ascontiguousarray(atlas[..., ::-1])
