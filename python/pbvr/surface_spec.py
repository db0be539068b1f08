"""Surface specifications as the command line and scene files give them.

``--surface SOURCE[:ALPHA[:COLOUR]]`` with SOURCE one of

- ``boundary``: the mesh's external faces (every cell type, quadratic faces curved);
- ``sideset:NAME``: an Exodus side set;
- ``patch:NAME``: an OpenFOAM boundary patch;
- ``clip``: the cut faces of the clip planes and box (the volume's faces where it is cut);
- a file: STL, OBJ, PLY, VTK polydata (``.vtp``, legacy ``.vtk``);

and ``--isosurface VALUE[:ALPHA[:COLOUR]]``: the surface where the field equals VALUE.
ALPHA is the opacity in [0, 1]; COLOUR a colour name or ``#rrggbb`` (matplotlib's names),
``R,G,B`` in [0, 1], or ``field``: the transfer function's colour map of the field (of the
colour field, with ``--color-field``) on the surface.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .errors import FormatError, OptionError

#: Defaults per kind: (opacity, colour; None = coloured by the field).
DEFAULTS = {
    "boundary": (0.3, (0.85, 0.85, 0.85)),
    "sideset": (0.5, (0.85, 0.85, 0.85)),
    "patch": (0.5, (0.85, 0.85, 0.85)),
    "file": (0.5, (0.85, 0.85, 0.85)),
    "clip": (1.0, None),
    "isosurface": (0.5, None),
}


@dataclass(frozen=True)
class SurfaceSpec:
    kind: str
    #: The side set's name, the file's path, the isosurface's value; None otherwise.
    target: object
    alpha: float
    #: RGB, or None: coloured by the field.
    colour: tuple | None

    @property
    def text(self) -> str:
        """The normalised form (what a scene file stores)."""
        colour = "field" if self.colour is None else ",".join(f"{c:g}" for c in self.colour)
        head = {"boundary": "boundary", "clip": "clip", "sideset": f"sideset:{self.target}",
                "patch": f"patch:{self.target}",
                "file": str(self.target), "isosurface": f"isosurface:{self.target!r}"}[self.kind]
        return f"{head}:{self.alpha:g}:{colour}"

    @property
    def label(self) -> str:
        if self.kind == "isosurface":
            return f"isosurface {self.target:g}"
        return {"boundary": "boundary", "clip": "clip faces", "sideset": f"side set {self.target}",
                "patch": f"patch {self.target}", "file": str(self.target)}[self.kind]


def parse_colour(text: str, what: str) -> tuple | None:
    """A colour: ``field`` (None), ``R,G,B`` in [0, 1], a name or ``#rrggbb``."""
    t = text.strip()
    if t.lower() == "field":
        return None
    if "," in t:
        try:
            rgb = tuple(float(v) for v in t.split(","))
        except ValueError:
            rgb = ()
        if len(rgb) != 3 or not all(0.0 <= c <= 1.0 for c in rgb):
            raise OptionError(f"{what}: colour {text!r} must be three numbers in [0, 1] (R,G,B)")
        return rgb
    from matplotlib.colors import to_rgb

    try:
        return tuple(float(c) for c in to_rgb(t))
    except ValueError:
        raise OptionError(f"{what}: unknown colour {text!r}: use a name (grey, red, ...), "
                          f"#rrggbb, R,G,B or field") from None


def _alpha(text: str, what: str) -> float:
    try:
        a = float(text)
    except ValueError:
        raise OptionError(f"{what}: opacity {text!r} is not a number in [0, 1]") from None
    if not 0.0 <= a <= 1.0:
        raise OptionError(f"{what}: opacity must be in [0, 1], got {a:g}")
    return a


def _is_number(text: str) -> bool:
    try:
        float(text)
        return True
    except ValueError:
        return False


def _style(parts: list, kind: str, what: str) -> tuple:
    """``(alpha, colour)`` from the parts after the source: [], [ALPHA], [ALPHA, COLOUR]."""
    alpha, colour = DEFAULTS[kind]
    if len(parts) > 2:
        raise OptionError(f"{what}: expected SOURCE[:ALPHA[:COLOUR]]")
    if parts:
        alpha = _alpha(parts[0], what)
    if len(parts) == 2:
        colour = parse_colour(parts[1], what)
    return alpha, colour


def parse_surface(text: str) -> SurfaceSpec:
    """A ``--surface`` value (or the normalised text of any spec)."""
    what = f"--surface {text}"
    parts = text.split(":")
    head = parts[0]
    if head == "isosurface":
        return parse_isosurface(":".join(parts[1:]))
    if head in ("boundary", "clip"):
        return SurfaceSpec(head, None, *_style(parts[1:], head, what))
    if head in ("sideset", "patch"):
        if len(parts) < 2 or not parts[1]:
            raise OptionError(f"{what}: name the {'side set' if head == 'sideset' else 'patch'}: "
                              f"{head}:NAME[:ALPHA[:COLOUR]]")
        return SurfaceSpec(head, parts[1], *_style(parts[2:], head, what))
    # A file: the style is what parses at the end (a path may hold ':').
    style = []
    while len(parts) > 1 and len(style) < 2:
        last = parts[-1]
        if (not style and (_is_number(last) or last.lower() == "field" or "," in last
                           or _colour_name(last))) or (style and _is_number(last)):
            style.insert(0, parts.pop())
        else:
            break
    if len(style) == 1 and not _is_number(style[0]):
        raise OptionError(f"{what}: give the opacity before the colour: FILE:ALPHA:COLOUR")
    path = ":".join(parts)
    if not path:
        raise OptionError(f"{what}: expected boundary, sideset:NAME, patch:NAME, clip or a surface file")
    return SurfaceSpec("file", path, *_style(style, "file", what))


def _colour_name(text: str) -> bool:
    from matplotlib.colors import is_color_like

    return not _is_number(text) and is_color_like(text)


def parse_isosurface(text: str) -> SurfaceSpec:
    """An ``--isosurface VALUE[:ALPHA[:COLOUR]]`` value."""
    what = f"--isosurface {text}"
    parts = text.split(":")
    try:
        value = float(parts[0])
    except ValueError:
        raise OptionError(f"{what}: the value {parts[0]!r} is not a number") from None
    if not math.isfinite(value):
        raise OptionError(f"{what}: the value must be finite")
    return SurfaceSpec("isosurface", value, *_style(parts[1:], "isosurface", what))


def check_files(texts) -> None:
    """Refuse, before any work, a surface file that is not there, or that does not start as its
    format does (its first bytes: an empty or foreign file fails now rather than after the
    sampling; the file is read whole when the surfaces are made)."""
    from pathlib import Path

    for t in texts:
        spec = parse_surface(t)
        if spec.kind != "file":
            continue
        path = Path(spec.target)
        if not path.is_file():
            raise OptionError(f"{spec.target}: no such surface file (--surface FILE[:ALPHA[:COLOUR]])")
        why = _foreign_surface(path)
        if why:
            raise FormatError(f"{path}: not a readable surface file ({why})")


#: How each surface format's files start (STL: ASCII ``solid`` or an 80-byte binary header).
_SURFACE_STARTS = {".ply": (b"ply",), ".vtk": (b"# vtk DataFile",)}


def _foreign_surface(path) -> str | None:
    """Why ``path`` cannot be a surface file of its suffix, judged by its first bytes (None:
    it may be)."""
    try:
        with open(path, "rb") as f:
            head = f.read(512)
            size = f.seek(0, 2)
    except OSError as e:
        return e.strerror or str(e)
    if not head.strip():
        return "an empty file"
    suffix = path.suffix.lower()
    starts = _SURFACE_STARTS.get(suffix)
    body = head.lstrip(b"\xef\xbb\xbf \t\r\n")
    if suffix == ".vtp":
        return None if body.startswith(b"<") else "not XML"
    if suffix == ".off":  # OFF, or a variant (COFF, NOFF, 4OFF, ...) on the first line
        return None if b"OFF" in body.split(b"\n", 1)[0] else "does not start as an .off file"
    if starts is not None and not body.startswith(starts):
        return f"does not start as a {suffix} file"
    if suffix == ".stl" and not body.startswith(b"solid") and (
            size < 84 or size != 84 + 50 * int.from_bytes(head[80:84], "little")):
        return "neither ASCII STL nor a binary STL of the size its triangle count gives"
    return None


def build(spec: SurfaceSpec, mesh, field: str, colour_field: str | None = None, clip=None,
          pieces_of=None):
    """The :class:`pbvr.surfaces.Surface` of ``spec`` for ``mesh`` (None for file surfaces
    drawn without a mesh), its isosurfaces of ``field``, coloured by ``colour_field`` (else
    ``field``) where the spec says ``field``. With ``pieces_of`` (the mesh given as pieces,
    ``pieces_of()`` a fresh iterator) the boundary is matched across the pieces and
    isosurfaces and cut faces are made piece by piece."""
    from . import surfaces as S

    shown = colour_field or field
    by_field = spec.colour is None
    if spec.kind == "file":
        surf = S.read_surface(spec.target)
        if by_field and surf.scalars is None:
            raise OptionError(f"{spec.target}: colour 'field' needs scalars on the surface, and "
                              f"the file has no point array to use; give a colour")
        return surf.with_style(alpha=spec.alpha, colour=spec.colour, name=spec.label)
    if mesh is None:
        raise OptionError(f"--surface {spec.text}: needs the mesh (a particle file has none)")
    # The meshes surfaces are made of cell by cell: the pieces, or the mesh read whole.
    parts = pieces_of if pieces_of is not None else (lambda: iter([mesh]))
    if spec.kind == "boundary":
        surf = S.boundary_of_pieces(pieces_of, shown if by_field else None) if pieces_of is not None \
            else S.boundary(mesh, shown if by_field else None)
    elif spec.kind in ("sideset", "patch"):
        if pieces_of is not None:
            surf = set_of_parts(spec, list(parts()), shown if by_field else None)
            if surf is None:
                raise no_set_error(spec)
        else:
            make = S.side_set if spec.kind == "sideset" else S.patch
            surf = make(mesh, spec.target, shown if by_field else None)
    elif spec.kind == "isosurface":
        by = colour_field if by_field else None
        surf = S.join_surfaces([S.isosurface(p, field, spec.target, colour_field=by) for p in parts()],
                               spec.label)
    elif spec.kind == "clip":
        planes = [] if clip is None else list(clip.planes)
        if not planes:
            raise OptionError("--surface clip: there is no --clip-plane or --clip-box to show")
        surf = S.join_surfaces([kept_by_planes(S.plane_section(p, pt, n, shown), clip, k)
                                for p in parts() for k, (pt, n) in enumerate(planes)], spec.label)
    else:  # pragma: no cover - parse_* make only the kinds above
        raise OptionError(f"unknown surface kind {spec.kind!r}")
    return surf.with_style(alpha=spec.alpha, colour=spec.colour, name=spec.label)


def set_of_parts(spec: SurfaceSpec, parts, field: str | None):
    """The side set or patch ``spec`` of a mesh held in ``parts`` (pieces, a decomposed
    case's processors): the union of the parts' shares in part order, or None where no part
    has it."""
    from . import surfaces as S

    key = "side_sets" if spec.kind == "sideset" else "patches"
    make = S.side_set if spec.kind == "sideset" else S.patch
    shares = [make(p, spec.target, field) for p in parts
              if spec.target in ((getattr(p, "sets", None) or {}).get(key, {}))]
    return S.join_surfaces(shares, spec.label) if shares else None


def no_set_error(spec: SurfaceSpec) -> OptionError:
    """The error for a side set or patch ``spec`` that no piece (or rank's part) has."""
    kind = "side set" if spec.kind == "sideset" else "patch"
    return OptionError(f"--surface {spec.text}: no piece has a {kind} {spec.target!r}")


def kept_by_planes(surf, clip, k: int):
    """The part of plane ``k``'s section kept by the other planes (triangles whose centroid
    they keep)."""
    import numpy as np

    from .surfaces import Surface

    others = [pl for j, pl in enumerate(clip.planes) if j != k]
    if not others or surf.n_triangles == 0:
        return surf
    c = surf.positions[surf.triangles].mean(axis=1)
    keep = np.ones(len(c), bool)
    for p, n in others:
        keep &= (c - np.asarray(p)) @ np.asarray(n) >= 0
    return Surface(surf.positions, surf.triangles[keep], surf.normals, surf.scalars, surf.alpha,
                   surf.colour, surf.name)
