"""The built-in sample: NASA's Blunt Fin, a 40 x 32 x 32 PLOT3D grid and its Q file, shipped
in ``pbvr/data/bluntfin``."""

from __future__ import annotations

from pathlib import Path

from ..mesh import Mesh
from .plot3d import read_plot3d


def sample_mesh(tetrahedra: bool = True) -> Mesh:
    """The built-in sample: NASA Blunt Fin (40 x 32 x 32 PLOT3D grid). ``tetrahedra=True``
    splits each of its 37,479 hexahedra into 6 tetrahedra (224,874 tets)."""
    here = Path(__file__).parent.parent / "data" / "bluntfin"
    mesh = read_plot3d(here / "bluntfinxyz.bin", here / "bluntfinq.bin", tetrahedra=tetrahedra)
    mesh.source = "bluntfin (built-in sample)"
    return mesh
