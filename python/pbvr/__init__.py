"""pbvr: particle-based volume rendering of large irregular volume meshes.

See docs/CONVENTIONS.md for the optical model, the density, the footprint rule and the
samplers that every part shares.
"""

import os as _os
import sys as _sys

if _os.path.basename(_sys.argv[0] if _sys.argv else "") == "pbvr":
    # The pbvr command owns its process: numpy's OpenBLAS starts a thread per core that spins
    # after start-up and after each BLAS call, beside pbvr's own threads (pbvr does not use
    # BLAS). One BLAS thread, set before numpy is imported (a library embedding pbvr decides
    # for itself).
    _os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from .api import estimate_particles, invalid_cells, render, sample, sample_mesh
from .camera import Camera
from .clip import Clip
from .defaults import (DEFAULT_REPETITIONS, DEFAULT_SIZE, default_particle_size,
                       default_unit_distance)
from .errors import FieldError, FormatError, MeshError, OptionError, PbvrError, PbvrWarning
from .foreign import read, to_pyvista
from .io import read_pieces
from .mesh import CellType, Mesh
from .output import save_image
from .particle_file import export_ply, load_particles, save_particles
from . import metrics
from .particles import ParticleSet
from .pipeline import PiecesSummary, sample_pieces
from .progressive import Frame, progressive
from .reference import reference
from .renderer import Renderer
from .scene import Scene
from .transfer import TransferFunction

def show(source=None, field=None, **options):
    """The viewer inline in a Jupyter notebook (:func:`pbvr.viewer.show`; needs pbvr[view]).
    ``source``: a :class:`pbvr.Mesh`, a path, a scene, None (the built-in sample), or a
    PyVista, VTK or meshio mesh (converted: :func:`pbvr.foreign.as_mesh`)."""
    from .foreign import as_mesh
    from .viewer import show as _show

    return _show(as_mesh(source), field, **options)


#: Submodules imported on first use as attributes (``pbvr.surfaces.boundary(mesh)`` after a
#: plain ``import pbvr``): they bring imports (mpi4py, the viewer's trame) or start-up work
#: that a render does not need.
_LAZY = frozenset({"distributed", "surfaces", "surface_spec", "viewer", "io", "memory",
                   "annotate", "display"})


def __getattr__(name):
    if name in _LAZY:
        import importlib

        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | _LAZY)


__version__ = "0.1.0"

__all__ = [
    "Camera", "CellType", "Clip", "DEFAULT_REPETITIONS", "DEFAULT_SIZE", "FieldError", "FormatError",
    "Frame", "Mesh", "MeshError", "OptionError", "ParticleSet", "PbvrError", "PbvrWarning",
    "PiecesSummary", "Renderer", "Scene", "TransferFunction", "default_particle_size",
    "default_unit_distance", "estimate_particles", "export_ply", "invalid_cells",
    "load_particles", "metrics", "progressive", "read", "read_pieces", "reference", "render",
    "sample", "sample_mesh", "sample_pieces", "save_image", "save_particles", "show",
    "to_pyvista",
]
