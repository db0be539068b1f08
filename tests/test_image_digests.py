"""Every front end keeps its image bits: the digests of ``tests/image_digests.py``'s cases (the
one-shot command line with each family of options, the API, the last progressive frame, the
viewer's still frame, a time series, ``mpiexec`` with 2 and 3 ranks and both distributions)
against those recorded in ``tests/data/image_digests.json``.

A change that alters an image on purpose records the new digests (``python
tests/image_digests.py --write``) and says in its message which cases changed and why."""

import json

import pytest

import image_digests


@pytest.fixture(scope="module")
def digests():
    return image_digests.compute()


def test_every_recorded_case_is_made(digests):
    recorded = json.loads(image_digests.DIGESTS.read_text())
    if image_digests.MPIEXEC is None:
        recorded = {k: v for k, v in recorded.items() if not k.startswith("mpi")}
    assert len(recorded) >= 40
    assert sorted(digests) == sorted(recorded)


def test_the_images_keep_their_bits(digests):
    recorded = json.loads(image_digests.DIGESTS.read_text())
    changed = {name: (recorded.get(name), got) for name, got in digests.items()
               if recorded.get(name) != got}
    assert not changed, f"images changed (recorded, now): {changed}"


def test_a_digest_sees_one_bit():
    import numpy as np

    a = np.zeros((4, 5, 3), dtype=np.float32)
    b = a.copy()
    b.view(np.uint32)[2, 3, 1] ^= 1
    assert image_digests.digest(a) != image_digests.digest(b)
    assert image_digests.digest(a) != image_digests.digest(a.reshape(5, 4, 3))
