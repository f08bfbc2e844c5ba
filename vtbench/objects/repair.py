"""Repair of imperfect (scanned) meshes so that inside and outside are well defined.

Scanned and decimated meshes (YCB google_16k, tsdf) are rarely 2-manifold: decimation pinches
vertices and leaves edges shared by four faces, scans leave small holes, exporters duplicate
faces or wind some of them the other way. What the estimators need is weaker than a manifold:
a *closed* surface in the mod-2 sense (every edge used by an even number of faces). The
signed distance then takes its sign by ray parity (open3d ``RaycastingScene``), which a pinched
vertex or an edge shared by four faces does not disturb, and the divergence theorem (volume,
outward normals) holds per consistently wound piece.

:func:`repair_mesh` (pure; per-corner UVs carried along):

1. drops degenerate faces (a repeated vertex or zero area) and duplicated faces (the same
   three vertices, whatever their order);
2. winds every face consistently with its neighbours across manifold edges (breadth-first over
   the faces, each connected piece on its own);
3. closes every hole whose boundary loop is flat enough to be fanned from its centroid (every
   fan triangle faces the loop's Newell normal) and whose perimeter is at most
   ``max_hole_fraction`` of the bounding-box diagonal (a small hole, not a missing side); the
   new faces take the UV of the boundary corner they start from;
4. turns every closed piece outward (positive signed volume).

It refuses (``VtbenchError``) only what stays unusable: open edges left after step 3 (a hole
too large or too folded to close), or edges shared by an odd number (>= 3) of faces.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from vtbench.errors import VtbenchError


@dataclass(frozen=True)
class RepairResult:
    """A repaired mesh: ``vertices`` (V, 3), ``faces`` (F, 3) int32, ``uv`` (F, 3, 2) per-corner
    UVs (None if none were given) and what was done (``actions``, one short phrase each; empty
    when the mesh was already closed and consistently wound outward). ``non_manifold_edges``:
    edges shared by more than two faces (kept; harmless for ray-parity signs)."""

    vertices: NDArray[np.float64]
    faces: NDArray[np.int32]
    uv: NDArray[np.float32] | None
    actions: tuple[str, ...]
    non_manifold_edges: int
    pinched_vertices: int

    @property
    def changed(self) -> bool:
        return bool(self.actions)

    def summary(self) -> str:
        """One line: what was done and what was kept."""
        kept = []
        if self.non_manifold_edges:
            kept.append(f"{self.non_manifold_edges} non-manifold edges")
        if self.pinched_vertices:
            kept.append(f"{self.pinched_vertices} pinched vertices")
        s = "; ".join(self.actions) if self.actions else "nothing to repair"
        if kept:
            s += f"; kept {' and '.join(kept)} (signed distances take their sign by ray parity)"
        return s


def edge_counts(faces: NDArray[np.integer]) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]:
    """Undirected edges of ``faces`` (F, 3): unique edges (E, 2) sorted per row, how many face
    sides use each (E,), and the edge index of every face side (F, 3)."""
    f = np.asarray(faces, dtype=np.int64)
    e = np.stack([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]], axis=1).reshape(-1, 2)
    e.sort(axis=1)
    uniq, inv, cnt = np.unique(e, axis=0, return_inverse=True, return_counts=True)
    return uniq, cnt, inv.reshape(-1, 3)


def is_closed(faces: NDArray[np.integer]) -> bool:
    """Every edge used by an even number of faces (a closed surface mod 2: ray parity defines
    inside and outside). Weaker than ``trimesh``'s ``is_watertight`` (exactly two)."""
    if len(faces) == 0:
        return False
    _, cnt, _ = edge_counts(faces)
    return bool(np.all(cnt % 2 == 0))


def _pinched_vertices(faces: NDArray[np.int64], n_vertices: int) -> int:
    """Vertices whose face fan falls apart into several pieces (joined only at the vertex)."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    f = np.asarray(faces, dtype=np.int64)
    F = len(f)
    # corners of the same vertex connected when their faces share an edge at that vertex
    corner_v = f.ravel()
    _, cnt, side = edge_counts(f)
    rows, cols = [], []
    # face sides: side k joins corners k and (k+1)%3; faces sharing an edge join their corners
    # at each of the edge's two vertices
    fs = np.repeat(np.arange(F), 3)
    ks = np.tile(np.arange(3), F)
    eid = side.ravel()
    order = np.argsort(eid, kind="stable")
    e_sorted = eid[order]
    starts = np.flatnonzero(np.r_[True, e_sorted[1:] != e_sorted[:-1]])
    ends = np.r_[starts[1:], len(e_sorted)]
    for s, t in zip(starts, ends):
        if t - s < 2:
            continue
        members = order[s:t]
        a = members[0]
        for b in members[1:]:
            for ka in (ks[a], (ks[a] + 1) % 3):
                va = f[fs[a], ka]
                kb = int(np.flatnonzero(f[fs[b]] == va)[0])
                rows.append(3 * fs[a] + ka)
                cols.append(3 * fs[b] + kb)
    g = sp.coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(3 * F, 3 * F))
    _, lab = connected_components(g, directed=False)
    per_vertex = np.zeros(n_vertices, np.int64)
    pairs = np.unique(np.stack([corner_v, lab], axis=1), axis=0)
    np.add.at(per_vertex, pairs[:, 0], 1)
    return int(np.count_nonzero(per_vertex > 1))


def _orient(faces: NDArray[np.int64]) -> tuple[NDArray[np.bool_], NDArray[np.int64]]:
    """Flip flags (F,) making neighbours across manifold edges consistent, and a piece label
    (F,) per face (pieces connected through manifold edges)."""
    f = np.asarray(faces, dtype=np.int64)
    F = len(f)
    _, cnt, side = edge_counts(f)
    eid = side.ravel()
    owner = np.repeat(np.arange(F), 3)
    manifold = cnt[eid] == 2
    order = np.argsort(eid[manifold], kind="stable")
    pairs = owner[manifold][order].reshape(-1, 2)
    sides = np.tile(np.arange(3), F)[manifold][order].reshape(-1, 2)
    nbr: list[list[tuple[int, int, int]]] = [[] for _ in range(F)]
    for (a, b), (ka, kb) in zip(pairs.tolist(), sides.tolist()):
        nbr[a].append((b, ka, kb))
        nbr[b].append((a, kb, ka))
    flip = np.zeros(F, bool)
    label = np.full(F, -1, np.int64)
    piece = 0
    for seed in range(F):
        if label[seed] >= 0:
            continue
        label[seed] = piece
        q = deque([seed])
        while q:
            a = q.popleft()
            for b, ka, kb in nbr[a]:
                # the direction in which face a (as flipped) traverses the shared edge
                fa0 = f[a, (ka + 1) % 3] if flip[a] else f[a, ka]
                fb0 = f[b, kb]
                if label[b] < 0:
                    label[b] = piece
                    # consistent neighbours traverse the shared edge in opposite directions
                    flip[b] = (fb0 == fa0)
                    q.append(b)
        piece += 1
    return flip, label


def _flip_faces(faces: NDArray[np.int64], uv: NDArray | None, which: NDArray[np.bool_]):
    f = faces.copy()
    f[which] = f[which][:, [0, 2, 1]]
    if uv is not None:
        uv = uv.copy()
        uv[which] = uv[which][:, [0, 2, 1]]
    return f, uv


def _boundary_loops(faces: NDArray[np.int64]) -> list[list[int]]:
    """Loops of boundary half-edges (edges used once), each a vertex list in the direction
    opposite to its face's (the winding a filling face must have)."""
    _, cnt, side = edge_counts(faces)
    nxt: dict[int, list[int]] = {}
    for fi, k in zip(*np.nonzero(cnt[side] == 1)):
        a, b = int(faces[fi, k]), int(faces[fi, (k + 1) % 3])
        nxt.setdefault(b, []).append(a)  # the hole runs b -> a
    loops = []
    while nxt:
        start = next(iter(nxt))
        loop = [start]
        v = start
        while True:
            outs = nxt.get(v)
            if not outs:
                break
            w = outs.pop()
            if not outs:
                del nxt[v]
            if w == start:
                break
            if w in loop:  # a pinched boundary vertex: split off the inner loop
                i = loop.index(w)
                loops.append(loop[i:])
                del loop[i + 1:]
                v = w
                continue
            loop.append(w)
            v = w
        if len(loop) >= 3:
            loops.append(loop)
    return [lp for lp in loops if len(lp) >= 3]


def repair_mesh(
    vertices: NDArray[np.float64],
    faces: NDArray[np.integer],
    uv: NDArray | None = None,
    *,
    max_hole_fraction: float = 1.0,
    where: str | Path | None = None,
) -> RepairResult:
    """Repair a welded mesh (``vertices`` (V, 3), ``faces`` (F, 3), optional per-corner ``uv``
    (F, 3, 2)) as the module docstring says. Raises :class:`VtbenchError` (naming ``where``)
    if it cannot be made closed."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64).copy()
    uvs = None if uv is None else np.asarray(uv, dtype=np.float32).copy()
    actions: list[str] = []
    diag = float(np.linalg.norm(v.max(axis=0) - v.min(axis=0))) if len(v) else 0.0

    # 1. degenerate and duplicated faces
    tri = v[f]
    area2 = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    degen = (f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 0] == f[:, 2]) | (area2 <= (1e-9 * max(diag, 1e-9)) ** 2)
    if degen.any():
        actions.append(f"removed {int(degen.sum())} degenerate faces")
        f, uvs = f[~degen], (None if uvs is None else uvs[~degen])
    key = np.sort(f, axis=1)
    _, first = np.unique(key, axis=0, return_index=True)
    if len(first) < len(f):
        actions.append(f"removed {len(f) - len(first)} duplicated faces")
        keep = np.sort(first)
        f, uvs = f[keep], (None if uvs is None else uvs[keep])
    if len(f) == 0:
        raise VtbenchError("mesh has no non-degenerate faces", where)

    # 2. consistent winding across manifold edges
    flip, label = _orient(f)
    if flip.any():
        actions.append(f"re-wound {int(flip.sum())} inconsistently wound faces")
        f, uvs = _flip_faces(f, uvs, flip)

    # 3. holes
    loops = _boundary_loops(f)
    filled = []
    if loops:
        new_v = [v]
        new_f, new_uv, new_lab = [], [], []
        corner_uv: dict[int, NDArray] = {}
        if uvs is not None:
            flat = f.ravel()
            cu = uvs.reshape(-1, 2)
            for i in range(len(flat)):
                corner_uv.setdefault(int(flat[i]), cu[i])
        face_of_vertex = np.zeros(len(v), np.int64)
        face_of_vertex[f.ravel()] = np.repeat(np.arange(len(f)), 3)
        n_next = len(v)
        for lp in loops:
            P = v[lp]
            per = float(np.linalg.norm(np.roll(P, -1, axis=0) - P, axis=1).sum())
            if per > max_hole_fraction * diag:
                continue
            c = P.mean(axis=0)
            nrm = np.cross(P - c, np.roll(P, -1, axis=0) - c)
            newell = nrm.sum(axis=0)
            if np.linalg.norm(newell) <= 0 or np.any(nrm @ newell <= 0):
                continue  # folded loop: a fan would cross itself
            new_v.append(c[None])
            ci = n_next
            n_next += 1
            for i in range(len(lp)):
                new_f.append((lp[i], lp[(i + 1) % len(lp)], ci))
                if uvs is not None:
                    u0 = corner_uv.get(lp[i], np.zeros(2, np.float32))
                    new_uv.append(np.stack([u0, u0, u0]))
            new_lab += [label[face_of_vertex[lp[0]]]] * len(lp)
            filled.append((len(lp), per))
        if filled:
            v = np.concatenate(new_v)
            f = np.concatenate([f, np.asarray(new_f, np.int64)])
            label = np.concatenate([label, np.asarray(new_lab, np.int64)])
            if uvs is not None:
                uvs = np.concatenate([uvs, np.asarray(new_uv, np.float32)])
            big = max(p for _, p in filled)
            actions.append(f"filled {len(filled)} holes ({sum(n for n, _ in filled)} boundary edges, "
                           f"largest {big * 100:.1f} cm around)")

    _, cnt, _ = edge_counts(f)
    open_edges = int(np.count_nonzero(cnt == 1))
    odd = int(np.count_nonzero((cnt % 2 == 1) & (cnt > 1)))
    if open_edges:
        rest = [lp for lp in _boundary_loops(f)]
        per = max((float(np.linalg.norm(np.roll(v[lp], -1, axis=0) - v[lp], axis=1).sum()) for lp in rest),
                  default=0.0)
        raise VtbenchError(
            f"mesh has {open_edges} open edges that no repair closes (largest hole {per * 100:.1f} cm around, "
            f"too large or too folded to fill); close the mesh (e.g. Poisson reconstruction)", where)
    if odd:
        raise VtbenchError(f"mesh has {odd} edges shared by an odd number (>= 3) of faces: inside and "
                           "outside are undefined there; clean the mesh", where)

    # 4. every closed piece outward
    tri = v[f]
    vol6 = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2]))
    piece_vol = np.bincount(label, weights=vol6)
    inward = piece_vol[label] < 0
    if inward.any():
        n_pieces = int(np.count_nonzero(piece_vol < 0))
        actions.append(f"turned {n_pieces} inward-wound piece{'s' if n_pieces > 1 else ''} outward")
        f, uvs = _flip_faces(f, uvs, inward)

    nm = int(np.count_nonzero(cnt > 2))
    pinched = _pinched_vertices(f, len(v))
    return RepairResult(v, f.astype(np.int32), uvs, tuple(actions), nm, pinched)
