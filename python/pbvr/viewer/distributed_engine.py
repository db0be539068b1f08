"""The viewer's engine under ``mpiexec pbvr view``: rank 0 serves the page; every step of
its engine (load a time step, sample a chunk of members, draw, make the surfaces, a still
image) is broadcast to the ranks, which run it on their share of the cells
(:class:`pbvr.distributed.RankState`), and the films are reduced to rank 0."""

from __future__ import annotations

import contextlib
import json
import threading

from ..distributed import RankState
from ..errors import PbvrError
from ..renderer import Renderer
from .engine import ViewEngine


class DistributedEngine(ViewEngine):
    """Rank 0's viewer engine whose sampling and drawing run on every rank of ``comm``;
    ``bounds``: those of the whole mesh (:func:`pbvr.distributed.global_bounds`, which every
    rank calls before rank 0 makes the engine), which the default camera frames. The other
    ranks run :func:`pbvr.distributed.serve_worker`."""

    def __init__(self, scene, parts, mesh, comm, bounds, **engine_options):
        self._comm, self._bounds = comm, bounds
        self._rank = RankState(parts, comm)
        self._held_upto = 0
        self._particles = 0
        self._view = None
        # Rank 0's collectives come from the engine's thread and from the server's (a
        # larger PNG, the close): one at a time, so that every rank sees them in one order.
        self._mpi = threading.RLock()
        self._stopped = False
        super().__init__(scene, mesh, **engine_options)

    @contextlib.contextmanager
    def _collective(self):
        """Rank 0's side of a step of all ranks: one at a time, none after the stop (the
        other ranks have left their loop)."""

        with self._mpi:
            if self._stopped:
                raise PbvrError("the viewer is closing")
            yield

    def _view_bounds(self):
        return self._bounds

    def _load(self, scene):
        # Every rank reads its share of the step; the page's field names and histogram
        # come from rank 0's first part with cells (as at launch).
        with self._collective():
            self._comm.bcast(("load", scene.to_dict()), root=0)
            self._rank.load(scene.to_dict())
            self._mpi_surface_key = ()
        own = [p for p in self._rank.parts if p.n_cells]
        if own:
            meta = getattr(self.mesh, "metadata", None) or {}
            own[0].metadata = {**meta, "time_step": scene.time_step}
            self.mesh = own[0]

    def still_image(self, scale=1):

        with self._lock:
            scene, camera, size = self.scene, self.camera, self.size
        with self._collective():
            if not self._rank.sets or self._view is None:
                raise PbvrError("no particles yet")
            view = {**self._view, "size": [size[0] * scale, size[1] * scale],
                    "camera": json.loads(camera.to_json())}
            # (The surfaces too: the image composites them over the background where
            # no particle is.)
            target = Renderer(scene.transfer, camera=camera, size=tuple(view["size"]),
                              background=scene.background, shading=scene.shading,
                              projection=scene.projection, threads=scene.threads,
                              surfaces=self._rank.surfaces)
            target.prepare(self._rank.sets[0])
            self._comm.bcast(("still", view), root=0)
            self._rank.still(view, target)
        return target.image_uint8()

    def _begin_view(self, scene, camera, size):
        super()._begin_view(scene, camera, size)
        self._view = {"scene": scene.to_dict(), "camera": json.loads(camera.to_json()),
                      "size": list(size)}

    def _drop_members(self):
        self._held_upto = 0

    _mpi_surface_key = ()

    def surfaces(self, scene):
        # Made by every rank together (the boundary's faces matched across the parts),
        # once per set of surface specs and field.
        key = (scene.surfaces, scene.field, scene.colour_field, repr(scene.clip))
        with self._collective():
            if key != self._mpi_surface_key:
                self._comm.bcast(("surfaces", scene.to_dict()), root=0)
                self._rank.make_surfaces(scene.to_dict())
                self._mpi_surface_key = key
            return self._rank.surfaces

    def _sample_chunk(self, scene, total, a, b):
        with self._collective():
            self._comm.bcast(("sample", scene.to_dict(), total, a, b), root=0)
            self._particles = self._rank.sample(scene.to_dict(), total, a, b)
            self._sets = self._rank.sets
            self._held_upto = b

    def _held(self):
        return self._held_upto

    def _draw_members(self, done, end):
        with self._collective():
            self._comm.bcast(("draw", self._view, done, end), root=0)
            r = self.renderer.prepare(self._rank.sets[0])
            self._rank.draw(self._view, done, end, target=r)
            return r.image_uint8()

    @property
    def particles(self):
        return self._particles

    def close(self):
        super().close()
        with self._mpi:  # (once: a second close sends nothing)
            if not self._stopped:
                self._comm.bcast(("stop",), root=0)
                self._stopped = True


def distributed_engine(scene, parts, mesh, comm, bounds, **engine_options) -> DistributedEngine:
    """Rank 0's :class:`DistributedEngine` of ``parts`` over ``comm``."""
    return DistributedEngine(scene, parts, mesh, comm, bounds, **engine_options)
