"""Cells from their faces (a polyhedral mesh: OpenFOAM's polyMesh, CGNS's NGON_n/NFACE_n,
VTK's polyhedra): hexahedra, prisms, pyramids and tetrahedra recognised from their faces, other
polyhedra split into tetrahedra on their cell and face centres (docs/CONVENTIONS.md item 10)."""

from __future__ import annotations

import numpy as np

from ..errors import FormatError
from ..mesh import CellType, Mesh  # noqa: F401

#: Hexahedra are recognised in chunks of this many cells (bounded scratch memory).
HEX_CHUNK = 1 << 17


def cells_of_faces(owner, neighbour, n_cells):
    """For each cell its faces and whether it owns them: ``(order, cell_start)``, ``order``
    the (face, owned) pairs sorted by cell."""
    faces = np.concatenate([np.arange(owner.size), np.arange(neighbour.size)])
    cells = np.concatenate([owner, neighbour])
    owned = np.concatenate([np.ones(owner.size, bool), np.zeros(neighbour.size, bool)])
    order = np.argsort(cells, kind="stable")
    counts = np.bincount(cells, minlength=n_cells)
    start = np.concatenate([[0], np.cumsum(counts)])
    return faces[order], owned[order], start, counts


def outward(face_pts: list, owned: bool) -> list:
    return face_pts if owned else face_pts[::-1]


def cell_shape(faces: list):
    """The VTK cell of one cell's outward faces (lists of point labels), or None."""
    sizes = sorted(len(f) for f in faces)
    pts = {p for f in faces for p in f}
    if sizes == [3, 3, 3, 3] and len(pts) == 4:
        a, b, c = faces[0]
        apex = (pts - {a, b, c}).pop()
        return CellType.TETRA, [a, c, b, apex]
    if sizes == [3, 3, 3, 3, 4] and len(pts) == 5:
        base = next(f for f in faces if len(f) == 4)
        apex = (pts - set(base)).pop()
        return CellType.PYRAMID, [base[0], base[3], base[2], base[1], apex]
    if sizes == [3, 3, 4, 4, 4] and len(pts) == 6:
        tris = [f for f in faces if len(f) == 3]
        bottom = list(tris[0])  # outward: pbvr's wedge has (0, 1, 2) facing out
        top = faces_above(bottom, faces, set(tris[1]))
        return (CellType.WEDGE, bottom + top) if top is not None else None
    if sizes == [4] * 6 and len(pts) == 8:
        bottom = list(faces[0][::-1])  # turned inwards: VTK's bottom face
        rest = [set(f) for f in faces[1:]]
        opposite = next((f for f in faces[1:] if not set(f) & set(bottom)), None)
        if opposite is None or sum(1 for f in rest if len(f & set(bottom)) == 2) != 4:
            return None
        top = faces_above(bottom, faces, set(opposite))
        return (CellType.HEXAHEDRON, bottom + top) if top is not None else None
    return None


def faces_above(bottom: list, faces: list, top_set: set):
    """The points joined to each point of ``bottom`` by an edge into ``top_set``."""
    edges = set()
    for f in faces:
        for i in range(len(f)):
            edges.add((f[i], f[(i + 1) % len(f)]))
            edges.add((f[(i + 1) % len(f)], f[i]))
    top = []
    for p in bottom:
        ends = [q for q in top_set if (p, q) in edges]
        if len(ends) != 1:
            return None
        top.append(ends[0])
    return top if len(set(top)) == len(top) else None


def polymesh_cells(points, offsets, labels, owner, neighbour, where: str):
    """The cells of a face-based polyhedral mesh (OpenFOAM's polyMesh layout: faces as loops
    of point labels, the internal ones first, each face's normal pointing out of its owner
    into its neighbour): see :func:`build_cells`. CGNS NGON_n/NFACE_n zones are read through it."""
    return build_cells(np.asarray(points, np.float64), np.asarray(offsets, np.int64),
                  np.asarray(labels, np.int64), np.asarray(owner, np.int64),
                  np.asarray(neighbour, np.int64), where)


def build_cells(points, offsets, labels, owner, neighbour, where: str):
    """The cells of a polyMesh: ``(points, types, cell offsets, connectivity, original
    cell of each mesh cell, (polyhedra split, pieces), sources)``; ``sources[k]``: the case
    points that added point ``len(points) + k`` is the mean of."""
    n_cells = int(max(owner.max() if owner.size else -1,
                      neighbour.max() if neighbour.size else -1)) + 1
    if owner.size and owner.min() < 0 or neighbour.size and neighbour.min() < 0:
        raise FormatError(f"{where}: negative cell labels in owner or neighbour")
    if n_cells > owner.size + neighbour.size:
        raise FormatError(f"{where}: {n_cells:,} cells for {owner.size:,} faces")
    face_of, owned, start, counts = cells_of_faces(owner, neighbour, n_cells)
    if np.any(counts < 4):
        c = int(np.flatnonzero(counts < 4)[0])
        raise FormatError(f"{where}: cell {c} has {int(counts[c])} faces (at least 4 needed)")
    sizes = np.diff(offsets)
    new_points, sources = [], []
    next_point = len(points)
    split = pieces = 0
    # Hexahedra in bulk: cells of 6 quadrilaterals.
    quads = np.zeros(n_cells, np.int64)
    np.add.at(quads, np.repeat(np.arange(n_cells), counts), sizes[face_of] == 4)
    hexlike = (counts == 6) & (quads == 6)
    done = np.zeros(n_cells, bool)
    if hexlike.any():
        cells_h = np.flatnonzero(hexlike)
        parts = [hexahedra_of_faces(cells_h[a:a + HEX_CHUNK], face_of, owned, start, offsets, labels)
                 for a in range(0, cells_h.size, HEX_CHUNK)]  # bounded scratch memory
        conn = np.concatenate([c for c, _ in parts])
        ok = np.concatenate([k for _, k in parts])
        done[cells_h[ok]] = True
        hex_cells, hex_conn = cells_h[ok], conn[ok]
    else:
        hex_cells, hex_conn = np.zeros(0, np.int64), np.zeros((0, 8), np.int64)
    cell_types = np.zeros(n_cells, np.uint8)
    cell_conn = [None] * n_cells
    for c in np.flatnonzero(~done):
        fs = [labels[offsets[f]:offsets[f + 1]].tolist() for f in
              face_of[start[c]:start[c + 1]]]
        own = owned[start[c]:start[c + 1]]
        faces = [outward(f, o) for f, o in zip(fs, own)]
        shape = cell_shape(faces)
        if shape is not None:
            cell_types[c] = int(shape[0])
            cell_conn[c] = shape[1]
            continue
        # A polyhedron: pieces on its centre (and the centres of its larger faces).
        pieces_here, next_point = split_polyhedron(points, faces, new_points, next_point,
                                                   sources)
        cell_types[c] = 255  # split
        cell_conn[c] = pieces_here
        split += 1
        pieces += len(pieces_here)
    # Assemble in cell order: the bulk hexahedra and the others, by their case cell.
    o_types, o_conn, o_origin = [], [], []
    for c in np.flatnonzero(~done):
        if cell_types[c] == 255:
            for t, nodes in cell_conn[c]:
                o_types.append(int(t))
                o_conn.append(nodes)
                o_origin.append(c)
        else:
            o_types.append(int(cell_types[c]))
            o_conn.append(cell_conn[c])
            o_origin.append(c)
    origin = np.concatenate([hex_cells, np.array(o_origin, np.int64)])
    types = np.concatenate([np.full(hex_cells.size, int(CellType.HEXAHEDRON), np.uint8),
                            np.array(o_types, np.uint8)])
    lengths = np.concatenate([np.full(hex_cells.size, 8, np.int64),
                              np.array([len(c) for c in o_conn], np.int64)])
    flat = np.concatenate([hex_conn.reshape(-1)] + [np.asarray(c, np.int64) for c in o_conn])
    order = np.argsort(origin, kind="stable")
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)[order]
    lengths, types, origin = lengths[order], types[order], origin[order]
    cell_offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    connectivity = flat[np.repeat(starts - cell_offsets[:-1], lengths) +
                        np.arange(int(cell_offsets[-1]))]
    all_points = np.vstack([points, np.asarray(new_points).reshape(-1, 3)]) if new_points \
        else points
    return all_points, types, cell_offsets, connectivity, origin, (split, pieces), sources


def split_polyhedron(points, faces: list, new_points: list, next_point: int,
                     sources: list | None = None) -> tuple:
    """A polyhedron of ``faces`` (loops of point indices, each counter-clockwise seen from
    outside) split on a point at its centre (the mean of its points): a triangular face into a
    tetrahedron, a quadrilateral into a pyramid, a larger polygon, on a point at its centre,
    into one tetrahedron per edge. The new points are appended to ``new_points`` and numbered
    from ``next_point``; with ``sources``, the points each new point is the mean of are
    appended to it too. Returns ``([(CellType, nodes), ...], next_point)``."""
    pts = sorted({p for f in faces for p in f})
    centre = next_point
    new_points.append(points[pts].mean(axis=0))
    if sources is not None:
        sources.append(pts)
    next_point += 1
    pieces = []
    for f in faces:
        if len(f) == 3:
            pieces.append((CellType.TETRA, [f[0], f[2], f[1], centre]))
        elif len(f) == 4:
            pieces.append((CellType.PYRAMID, [f[0], f[3], f[2], f[1], centre]))
        else:
            fc = next_point
            new_points.append(points[f].mean(axis=0))
            if sources is not None:
                sources.append(list(f))
            next_point += 1
            for i in range(len(f)):
                a, b = f[i], f[(i + 1) % len(f)]
                pieces.append((CellType.TETRA, [fc, b, a, centre]))
    return pieces, next_point


def hexahedra_of_faces(cells, face_of, owned, start, offsets, labels):
    """VTK hexahedra of cells of 6 quadrilateral faces, in bulk: ``(conn (m, 8), ok)``; ``ok``
    is false where the faces do not close a hexahedron (those cells are taken one by one)."""
    m = cells.size
    idx = start[cells][:, None] + np.arange(6)
    f = face_of[idx]                                            # (m, 6)
    quads = labels[offsets[f][..., None] + np.arange(4)]        # (m, 6, 4)
    own = owned[idx]
    quads = np.where(own[..., None], quads, quads[..., ::-1])   # outward
    bottom = quads[:, 0, ::-1]                                  # inwards: VTK's bottom
    # Edges of the other faces, both directions.
    other = quads[:, 1:]                                        # (m, 5, 4)
    a = other.reshape(m, 20)
    b = np.roll(other, -1, axis=2).reshape(m, 20)
    src = np.concatenate([a, b], axis=1)                        # (m, 40)
    dst = np.concatenate([b, a], axis=1)
    in_bottom = (dst[..., None] == bottom[:, None, :]).any(-1)
    top = np.empty((m, 4), np.int64)
    ok = np.ones(m, bool)
    for i in range(4):
        hit = (src == bottom[:, i:i + 1]) & ~in_bottom
        first = np.argmax(hit, axis=1)
        ok &= hit.any(axis=1)
        ends = np.where(hit, dst, -1)
        # Exactly one distinct point above.
        ok &= (ends.max(axis=1) == np.where(hit, dst, np.iinfo(np.int64).max).min(axis=1))
        top[:, i] = dst[np.arange(m), first]
    conn = np.concatenate([bottom, top], axis=1)
    srt = np.sort(conn, axis=1)
    ok &= np.all(srt[:, 1:] != srt[:, :-1], axis=1)
    # The six faces hold exactly the eight points.
    allp = np.sort(quads.reshape(m, 24), axis=1)
    distinct = 1 + np.count_nonzero(allp[:, 1:] != allp[:, :-1], axis=1)
    ok &= distinct == 8
    return conn, ok


# --- fields ---------------------------------------------------------------------------------
