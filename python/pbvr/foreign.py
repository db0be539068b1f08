"""Other libraries' meshes wherever a mesh goes, and particles back to PyVista.

:func:`as_mesh` converts a PyVista dataset (:func:`pbvr.io.from_pyvista`), a VTK dataset or
multiblock (:meth:`pbvr.Mesh.from_vtk`) or a ``meshio.Mesh`` (:func:`pbvr.io.from_meshio`);
:func:`pbvr.sample`, :func:`pbvr.read` (:func:`read`) and :func:`pbvr.show` take them so. The
kind of an object is told by the package its class comes from, so none of these libraries is
imported unless such an object is given. :func:`to_pyvista` makes a particle set a
``pyvista.PolyData``.
"""

from __future__ import annotations

import numpy as np

from . import io
from .errors import OptionError
from .mesh import Mesh


def kind(obj) -> str | None:
    """``"pyvista"``, ``"vtk"`` or ``"meshio"``: the library whose mesh ``obj`` is (by the
    package of its class or a base class), else None."""
    for cls in type(obj).__mro__:
        top = (cls.__module__ or "").split(".", 1)[0]
        if top == "pyvista":
            return "pyvista"
        if top in ("vtkmodules", "vtk"):
            return "vtk"
        if top == "meshio":
            return "meshio"
    return None


def as_mesh(obj, source: str | None = None):
    """``obj`` as a :class:`pbvr.Mesh` where it is a PyVista, VTK or meshio mesh (converted;
    ``source`` names it in messages); anything else is given back as it is."""
    which = kind(obj)
    if which is None or isinstance(obj, Mesh):
        return obj
    name = source or f"<{which} {type(obj).__name__}>"
    if which == "pyvista":
        return io.from_pyvista(obj, name)
    if which == "vtk":
        return Mesh.from_vtk(obj, name)
    return io.from_meshio(obj, name)


def read(path, *, q=None, tetrahedra: bool = False, time_step: int | None = None) -> Mesh:
    """:func:`pbvr.io.read` of a path; a PyVista, VTK or meshio mesh given instead is
    converted (:func:`as_mesh`; ``q``, ``tetrahedra`` and ``time_step`` apply to files)."""
    if kind(path) is None:
        return io.read(path, q=q, tetrahedra=tetrahedra, time_step=time_step)
    if q is not None or tetrahedra or time_step is not None:
        raise OptionError(f"a Q file, splitting into tetrahedra and a time step apply to "
                          f"files; this is a {kind(path)} object already in memory")
    return as_mesh(path)


def to_pyvista(particles):
    """The particles of a :class:`pbvr.ParticleSet` as a ``pyvista.PolyData`` of vertices:
    point arrays ``scalar`` (the field's value, the active scalars), ``normals`` (the active
    normals; zero where a particle has none), ``member`` (its ensemble member, int32) and,
    with a colour field, ``colour`` (its value there)."""
    from .particles import ParticleSet

    if not isinstance(particles, ParticleSet):
        raise OptionError(f"to_pyvista takes a pbvr.ParticleSet, got {type(particles).__name__}")
    try:
        import pyvista
    except ImportError:
        raise OptionError("to_pyvista needs pyvista (pip install pbvr[pyvista])") from None
    poly = pyvista.PolyData(np.asarray(particles.positions, dtype=np.float32))
    poly.point_data["scalar"] = np.asarray(particles.scalars, dtype=np.float32)
    poly.point_data["normals"] = np.asarray(particles.normals, dtype=np.float32)
    poly.point_data["member"] = particles.member_index
    if particles.colour_scalars is not None:
        poly.point_data["colour"] = np.asarray(particles.colour_scalars, dtype=np.float32)
    poly.point_data.active_scalars_name = "scalar"
    poly.point_data.active_normals_name = "normals"
    return poly
