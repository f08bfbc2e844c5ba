"""Seeded synthetic images for vision tests and benchmarks: cluttered backgrounds and a
textured box. Independent of the object registry so the estimator can be checked on its own.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from vtbench.render.mesh import TexturedMesh


def clutter_image(height: int, width: int, seed: int, n_shapes: int = 120) -> NDArray[np.uint8]:
    """(H, W, 3) BGR clutter: overlapping random rectangles, ellipses, lines and text on a
    smooth gradient, slightly blurred, with sensor-like noise. Rich in SIFT keypoints, so a
    detector has to reject many distractors."""
    import cv2

    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:height, 0:width].astype(np.float32)
    base = rng.uniform(40, 200, 3)
    grad = rng.uniform(-60, 60, (2, 3))
    img = base + (xx[..., None] / width) * grad[0] + (yy[..., None] / height) * grad[1]
    img = np.clip(img, 0, 255).astype(np.uint8)
    for _ in range(n_shapes):
        c = tuple(int(v) for v in rng.integers(0, 256, 3))
        kind = rng.integers(0, 4)
        x, y = int(rng.integers(0, width)), int(rng.integers(0, height))
        s = int(rng.integers(6, max(8, min(width, height) // 5)))
        if kind == 0:
            cv2.rectangle(img, (x, y), (x + s, y + int(rng.integers(4, s + 5))), c, -1)
        elif kind == 1:
            cv2.ellipse(img, (x, y), (s // 2 + 1, int(rng.integers(2, s // 2 + 3))),
                        float(rng.uniform(0, 180)), 0, 360, c, -1)
        elif kind == 2:
            cv2.line(img, (x, y), (x + int(rng.integers(-s, s)), y + int(rng.integers(-s, s))), c,
                     int(rng.integers(1, 4)))
        else:
            txt = "".join(chr(int(v)) for v in rng.integers(65, 91, int(rng.integers(2, 7))))
            cv2.putText(img, txt, (x, y), int(rng.integers(0, 8)), float(rng.uniform(0.4, 1.5)), c,
                        int(rng.integers(1, 3)))
    img = cv2.GaussianBlur(img, (3, 3), 0.7)
    noise = rng.normal(0, 2.0, img.shape)
    return np.clip(img.astype(np.float64) + noise, 0, 255).astype(np.uint8)


def textured_box(size: tuple[float, float, float] = (0.06, 0.158, 0.21), seed: int = 0,
                 texture_px: int = 1024) -> TexturedMesh:
    """A box of ``size`` (m, x/y/z) centred at the origin, each face with its own patch of a
    seeded clutter texture (3 x 2 atlas), outward faces counter-clockwise."""
    sx, sy, sz = (s / 2.0 for s in size)
    tex = clutter_image(texture_px * 2 // 3, texture_px, seed, n_shapes=260)
    # faces: (normal axis, sign); corners listed counter-clockwise seen from outside
    quads = [
        [(sx, -sy, -sz), (sx, sy, -sz), (sx, sy, sz), (sx, -sy, sz)],  # +x
        [(-sx, sy, -sz), (-sx, -sy, -sz), (-sx, -sy, sz), (-sx, sy, sz)],  # -x
        [(sx, sy, -sz), (-sx, sy, -sz), (-sx, sy, sz), (sx, sy, sz)],  # +y
        [(-sx, -sy, -sz), (sx, -sy, -sz), (sx, -sy, sz), (-sx, -sy, sz)],  # -y
        [(-sx, -sy, sz), (sx, -sy, sz), (sx, sy, sz), (-sx, sy, sz)],  # +z
        [(-sx, sy, -sz), (sx, sy, -sz), (sx, -sy, -sz), (-sx, -sy, -sz)],  # -z
    ]
    verts: list[Any] = []
    faces: list[Any] = []
    uvs: list[Any] = []
    for k, q in enumerate(quads):
        col, row = k % 3, k // 3
        u0, u1 = col / 3 + 0.005, (col + 1) / 3 - 0.005
        v0, v1 = row / 2 + 0.005, (row + 1) / 2 - 0.005
        quv = [(u0, v0), (u1, v0), (u1, v1), (u0, v1)]
        base = len(verts)
        verts.extend(q)
        for tri in ((0, 1, 2), (0, 2, 3)):
            faces.append([base + t for t in tri])
            uvs.append([quv[t] for t in tri])
    return TexturedMesh(np.array(verts, float), np.array(faces, np.int32), np.array(uvs, np.float32), tex)
