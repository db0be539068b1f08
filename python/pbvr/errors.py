"""The exception hierarchy of pbvr.

Every error that bad input can cause is a :class:`PbvrError`; the CLI prints its message on one
line and exits with a non-zero status. The subclasses also derive from the built-in exception a
Python user would expect, so ``except ValueError`` keeps working.
"""


class PbvrError(Exception):
    """Base class of every error pbvr raises on purpose."""


class MeshError(PbvrError, ValueError):
    """A mesh is malformed: lengths, indices, cell types, empty meshes."""


class FieldError(PbvrError, KeyError):
    """A field does not exist, has the wrong shape, or holds NaN/Inf values."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


class FormatError(PbvrError, ValueError):
    """A file cannot be read: wrong magic, truncated, inconsistent sizes."""


class OptionError(PbvrError, ValueError):
    """An option value is malformed (opacity spec, size, range, colour map, camera)."""


class PbvrWarning(UserWarning):
    """Something was skipped (degenerate or inverted cells, unreadable cell types); the result
    is still valid."""


def warn_invalid_cells(source: str, stats: dict, stacklevel: int = 3) -> None:
    """One warning for the degenerate and inverted cells that sampling (or the reference)
    skipped, from the core's stats, if any."""
    import warnings

    skipped = {k: stats.get(k, 0) for k in ("degenerate_cells", "inverted_cells") if stats.get(k)}
    if skipped:
        warnings.warn(f"{source}: skipped " + ", ".join(
            f"{n} {k.replace('_cells', '')}" for k, n in skipped.items()) + " cells", PbvrWarning,
            stacklevel=stacklevel)
