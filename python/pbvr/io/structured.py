"""Structured grids as unstructured cells.

A structured block of ``ni x nj x nk`` points numbers its points ``p = i + ni*(j + nj*k)`` (i
fastest, Fortran order) and its cells the same way over ``(ni-1) x (nj-1) x (nk-1)``.

The hexahedron of cell ``(i, j, k)`` lists its nodes in VTK order::

    0 (i,j,k)    1 (i+1,j,k)    2 (i+1,j+1,k)    3 (i,j+1,k)
    4 (i,j,k+1)  5 (i+1,j,k+1)  6 (i+1,j+1,k+1)  7 (i,j+1,k+1)

:func:`split_hexahedra_to_tetrahedra` cuts each hexahedron into the six tetrahedra around its
diagonal from local node 0 to node 6 (the Kuhn/Freudenthal split, :data:`HEX_TO_TETS`). Every
hexahedron of a structured grid uses the same diagonal direction, so the quadrilateral faces two
neighbours share are cut along the same diagonal and the tetrahedra conform.
"""

from __future__ import annotations

import numpy as np

from ..errors import MeshError
from ..mesh import CellType, Mesh

#: Local hexahedron nodes of the six tetrahedra; each is positively oriented (VTK:
#: ``(p1-p0) . ((p2-p0) x (p3-p0)) > 0``) on a positively oriented hexahedron.
HEX_TO_TETS = np.array([(0, 1, 2, 6), (0, 2, 3, 6), (0, 3, 7, 6),
                        (0, 7, 4, 6), (0, 4, 5, 6), (0, 5, 1, 6)], dtype=np.int64)

_HEX_CORNERS = ((0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0),
                (0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1))


def structured_hexahedra(ni: int, nj: int, nk: int) -> np.ndarray:
    """The ``((ni-1)(nj-1)(nk-1), 8)`` int64 VTK hexahedron connectivity of a structured block."""
    ni, nj, nk = int(ni), int(nj), int(nk)
    if min(ni, nj, nk) < 1:
        raise MeshError(f"structured block dimensions must be positive, got {ni}x{nj}x{nk}")
    base = ((np.arange(nk - 1, dtype=np.int64)[:, None, None] * nj
             + np.arange(nj - 1, dtype=np.int64)[None, :, None]) * ni
            + np.arange(ni - 1, dtype=np.int64)[None, None, :]).reshape(-1)
    corner = np.array([di + ni * (dj + nj * dk) for di, dj, dk in _HEX_CORNERS], dtype=np.int64)
    return base[:, None] + corner[None, :]


def split_hexahedra_to_tetrahedra(mesh: Mesh) -> Mesh:
    """Split every hexahedron of ``mesh`` into the six tetrahedra of :data:`HEX_TO_TETS`.

    Points and point data are kept; each cell-data row is repeated for the six tetrahedra of its
    hexahedron. Tetrahedron ``t`` of the hexahedron with id ``h`` gets the id ``6*h + t``, so a
    mesh with the default ids ``0..m-1`` gives tetrahedra numbered ``0..6m-1`` in order.
    A ``metadata`` attribute, if the mesh has one, is copied.
    """
    hexes = mesh.cell_types == int(CellType.HEXAHEDRON)
    if not hexes.all():
        kinds = ", ".join(f"{n} {k}" for k, n in mesh.cell_type_counts().items()
                          if k != CellType.HEXAHEDRON.name)
        raise MeshError(f"{mesh.source}: only hexahedra can be split into tetrahedra, "
                        f"found {kinds}")
    m = mesh.n_cells
    tets = mesh.connectivity.reshape(m, 8)[:, HEX_TO_TETS].reshape(-1)
    ids = (mesh.cell_ids[:, None] * np.uint64(6) + np.arange(6, dtype=np.uint64)).reshape(-1)
    out = Mesh(mesh.points, np.full(6 * m, int(CellType.TETRA), dtype=np.uint8),
               np.arange(0, 24 * m + 1, 4, dtype=np.int64), tets,
               point_data=dict(mesh.point_data),
               cell_data={k: np.repeat(np.asarray(v), 6, axis=0)
                          for k, v in mesh.cell_data.items()},
               cell_ids=ids, source=mesh.source)
    if hasattr(mesh, "metadata"):
        out.metadata = dict(mesh.metadata)
    return out
