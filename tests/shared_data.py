"""The real datasets beside the repository (``../shared/data`` from its root, or ``$PBVR_DATA``)
and the mark of the tests that read them: such a test is skipped, naming the missing path,
where the data is absent, and the run's summary counts them (tests/conftest.py)."""

import os
from pathlib import Path

import pytest

#: The shared datasets: ``$PBVR_DATA``, else ``../shared/data`` beside the repository.
DATA = Path(os.environ.get("PBVR_DATA") or
            Path(__file__).resolve().parents[1].parent / "shared" / "data")


def needs(*paths):
    """The marks of a test that reads ``paths`` (relative to :data:`DATA`): ``shared_data``,
    and a skip naming the first one absent."""
    missing = [p for p in paths if not (DATA / p).exists()]
    reason = f"needs the shared data: {DATA / missing[0]} is absent" if missing else ""
    return [pytest.mark.shared_data, pytest.mark.skipif(bool(missing), reason=reason)]
