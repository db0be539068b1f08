"""pbvr: particle-based volume rendering of large irregular volume meshes.

See docs/CONVENTIONS.md for the optical model, the density, the footprint rule and the
samplers that every part shares.
"""

from .api import (DEFAULT_REPETITIONS, DEFAULT_SIZE, PbvrWarning, default_particle_size,
                  default_unit_distance, estimate_particles, render, sample, sample_mesh,
                  sample_pieces, save_image)
from .camera import Camera
from .errors import FieldError, FormatError, MeshError, OptionError, PbvrError
from .io import read, read_pieces
from .mesh import CellType, Mesh
from .particle_file import export_ply, load_particles, save_particles
from . import metrics
from .particles import ParticleSet
from .reference import reference
from .transfer import TransferFunction

__version__ = "0.1.0"

__all__ = [
    "Camera", "CellType", "DEFAULT_REPETITIONS", "DEFAULT_SIZE", "FieldError", "FormatError",
    "Mesh", "MeshError", "OptionError", "ParticleSet", "PbvrError", "PbvrWarning",
    "TransferFunction", "default_particle_size", "default_unit_distance", "estimate_particles",
    "export_ply", "load_particles", "metrics", "read", "read_pieces", "reference", "render",
    "sample", "sample_mesh", "sample_pieces", "save_image", "save_particles",
]
