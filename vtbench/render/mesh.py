"""A textured triangle mesh: the one mesh type the renderer, the rig and the estimators share."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray


@dataclass
class TexturedMesh:
    """Triangle mesh with one texture image.

    Shapes: ``vertices`` (V, 3) float64 metres; ``faces`` (F, 3) int32 counter-clockwise seen
    from outside (outward normals); ``uv`` (F, 3, 2) float32 texture coordinates per face corner,
    OBJ convention (u to the right, v up, (0, 0) at the bottom-left of the image);
    ``texture`` (H, W, 3) uint8 BGR.
    """

    vertices: NDArray[np.float64]
    faces: NDArray[np.int32]
    uv: NDArray[np.float32]
    texture: NDArray[np.uint8]

    def __post_init__(self) -> None:
        self.vertices = np.ascontiguousarray(self.vertices, dtype=np.float64)
        self.faces = np.ascontiguousarray(self.faces, dtype=np.int32)
        self.uv = np.ascontiguousarray(self.uv, dtype=np.float32)
        self.texture = np.ascontiguousarray(self.texture, dtype=np.uint8)
        F = len(self.faces)
        if self.vertices.ndim != 2 or self.vertices.shape[1] != 3:
            raise ValueError(f"vertices must be (V, 3), got {self.vertices.shape}")
        if self.faces.shape != (F, 3) or self.uv.shape != (F, 3, 2):
            raise ValueError(f"faces (F, 3) and uv (F, 3, 2) expected, got {self.faces.shape}, {self.uv.shape}")
        if self.texture.ndim != 3 or self.texture.shape[2] != 3:
            raise ValueError(f"texture must be (H, W, 3) BGR, got {self.texture.shape}")

    @property
    def n_faces(self) -> int:
        return len(self.faces)

    @property
    def bounds(self) -> NDArray[np.float64]:
        """(2, 3): min and max corner."""
        return np.stack([self.vertices.min(axis=0), self.vertices.max(axis=0)])

    @property
    def extents(self) -> NDArray[np.float64]:
        b = self.bounds
        return b[1] - b[0]

    def transformed(self, T: NDArray[np.float64]) -> TexturedMesh:
        """The mesh with vertices mapped by the 4x4 transform ``T`` (texture shared)."""
        v = self.vertices @ T[:3, :3].T + T[:3, 3]
        return TexturedMesh(v, self.faces, self.uv, self.texture)

    def to_trimesh(self):  # -> trimesh.Trimesh (geometry only; merged vertices)
        import trimesh

        return trimesh.Trimesh(vertices=self.vertices.copy(), faces=self.faces.copy(), process=True)

    def content_hash(self) -> str:
        """SHA-256 of geometry, UVs and texture: a cache key for derived models."""
        h = hashlib.sha256()
        for a in (self.vertices, self.faces, self.uv, self.texture):
            h.update(str(a.shape).encode())
            h.update(np.ascontiguousarray(a).tobytes())
        return h.hexdigest()

    @staticmethod
    def concatenate(meshes: list[TexturedMesh]) -> TexturedMesh:
        """Merge meshes into one, packing their textures side by side (UVs remapped)."""
        h = max(m.texture.shape[0] for m in meshes)
        widths = [m.texture.shape[1] for m in meshes]
        W = sum(widths)
        atlas = np.zeros((h, W, 3), np.uint8)
        verts, faces, uvs = [], [], []
        off_v, off_x = 0, 0
        for m, w in zip(meshes, widths):
            th = m.texture.shape[0]
            atlas[h - th :, off_x : off_x + w] = m.texture  # bottom-aligned: v=0 at the bottom
            uv = m.uv.copy()
            uv[..., 0] = (off_x + uv[..., 0] * w) / W
            uv[..., 1] = uv[..., 1] * th / h
            verts.append(m.vertices)
            faces.append(m.faces + off_v)
            uvs.append(uv)
            off_v += len(m.vertices)
            off_x += w
        return TexturedMesh(np.concatenate(verts), np.concatenate(faces), np.concatenate(uvs), atlas)


def box_mesh(
    extents: NDArray[np.float64],
    texture: NDArray[np.uint8],
    T: NDArray[np.float64] | None = None,
    uv_rect: tuple[float, float, float, float] = (0.0, 0.0, 1.0, 1.0),
) -> TexturedMesh:
    """A box of ``extents`` (3,) centred at the origin of frame ``T`` (4, 4): 24 vertices, 12
    faces counter-clockwise from outside, every face mapped to the texture rectangle
    ``uv_rect = (u0, v0, u1, v1)`` (OBJ convention)."""
    h = np.asarray(extents, dtype=float) / 2
    u0, v0, u1, v1 = uv_rect
    quad = [(u0, v0), (u1, v0), (u1, v1), (u0, v1)]
    V: list[Any] = []
    F: list[Any] = []
    UV: list[Any] = []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            n = np.zeros(3)
            n[axis] = sign
            a, b = [k for k in range(3) if k != axis]
            ea, eb = np.zeros(3), np.zeros(3)
            ea[a], eb[b] = h[a], h[b]
            if np.dot(np.cross(ea, eb), n) < 0:
                ea, eb = eb, ea
            base = len(V)
            for sa, sb in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                V.append(n * h + sa * ea + sb * eb)
            F += [[base, base + 1, base + 2], [base, base + 2, base + 3]]
            UV += [[quad[0], quad[1], quad[2]], [quad[0], quad[2], quad[3]]]
    Va = np.asarray(V)
    if T is not None:
        Va = Va @ np.asarray(T)[:3, :3].T + np.asarray(T)[:3, 3]
    return TexturedMesh(Va, np.asarray(F, np.int32), np.asarray(UV, np.float32), texture)
