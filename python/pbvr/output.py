"""Where pbvr writes: the one rule that keeps users' files safe.

An output path must have the expected suffix and an existing directory; an existing file is
replaced only if pbvr wrote it (``written_by_pbvr(path)``) or the user said ``--force``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

from .errors import OptionError


def check_output(path, suffixes: tuple, written_by_pbvr: Callable[[Path], bool], *,
                 what: str, force: bool = False) -> Path:
    """``path`` checked as an output of one of ``suffixes`` (``what`` names it in errors)."""
    path = Path(path)
    if path.suffix.lower() not in suffixes:
        raise OptionError(f"{path}: {what} must end in {' or '.join(suffixes)}")
    if path.is_dir():
        raise OptionError(f"{path}: is a directory")
    if path.exists() and not force and not written_by_pbvr(path):
        raise OptionError(f"{path}: exists and was not written by pbvr; use --force to replace it")
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise OptionError(f"{path}: directory {parent} does not exist")
    return path
