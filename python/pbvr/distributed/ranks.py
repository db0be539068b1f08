"""The ranks other than 0 under ``mpiexec pbvr view``: their state (:class:`RankState`) and
the loop that does what rank 0 asks (:func:`serve_worker`)."""

from __future__ import annotations



from .. import defaults
from ..api import sample
from ..renderer import Renderer
from .exchange import exchange, member_template
from .partition import scene_parts, summary
from .reduce import reduce_films
from .partition import clip_colour, field_and_range
from .surfaces import surfaces_of_parts


class RankState:
    """What each rank keeps for the viewer: its parts of the mesh, its members' particles and
    a renderer of its own members."""

    def __init__(self, parts, comm):
        self.parts, self.comm = parts, comm
        self.sets: list = []
        self.local = None
        self.view = None
        self.surfaces: list = []

    def load(self, scene_dict: dict) -> None:
        """Collective: this rank's parts of the scene's mesh (another time step), read anew;
        the particles and surfaces of the old ones are dropped."""
        from ..scene import Scene

        self.parts, _ = scene_parts(Scene.from_dict(scene_dict), self.comm)
        self.sets, self.surfaces = [], []

    def make_surfaces(self, scene_dict: dict) -> list:
        """Collective: the scene's surfaces, whole on every rank (:func:`surfaces_of_parts`),
        kept for the draws that follow."""
        from ..scene import Scene

        scene = Scene.from_dict(scene_dict)
        self.surfaces = []
        if scene.surfaces:
            field = summary(self.parts, scene.field, self.comm)[0]
            self.surfaces = surfaces_of_parts(scene.surfaces, self.parts, field, self.comm,
                                              threads=scene.threads,
                                              colour_field=scene.colour_field, clip=scene.clip)
        return self.surfaces

    def sample(self, scene_dict: dict, total: int, a: int, b: int) -> int:
        """Collective: members ``a..b-1`` sampled by every rank in its cells and moved to their
        owners; returns the particles the ranks hold in all."""
        from ..scene import Scene

        scene = Scene.from_dict(scene_dict)
        comm = self.comm
        if a == 0:
            self.sets = []
        field, bounds, scalar_range = field_and_range(self.parts, scene.field, scene.scalar_range,
                                                       comm)
        sigma, dt, _ = defaults.parameters(bounds, scene.particle_size, scene.unit_distance,
                                           scene.size, scene.projection, scene.subpixel)
        extra = clip_colour(self.parts, comm, scene.clip, scene.colour_field, scene.colour_range)
        sets = [sample(p, field, scene.transfer, repetitions=total, members=range(a, b),
                       scalar_range=scalar_range, particle_size=sigma, unit_distance=dt,
                       size=scene.size, projection=scene.projection, sampler=scene.sampler,
                       seed=scene.seed, subpixel=scene.subpixel, threads=scene.threads,
                       warn_skipped=False, **extra)
                for p in self.parts if p.n_cells]
        for st in sets:
            st.options["bounds"] = (tuple(map(float, bounds[0])), tuple(map(float, bounds[1])))
        template, colours, _, _ = member_template(sets, comm, b - a, first_member=a)
        mine, _ = exchange(sets or [template], total, comm, template, window=range(a, b),
                           colours=colours)
        self.sets.append(mine)
        return comm.allreduce(len(mine))

    def draw(self, view: dict, done: int, end: int, target=None):
        """Collective: each rank adds its members ``done..end-1`` to its film; the films are
        summed into ``target`` (rank 0's display renderer)."""
        from ..camera import Camera
        from ..scene import Scene

        scene = Scene.from_dict(view["scene"])
        camera = Camera.from_dict(view["camera"])
        if self.local is None:
            # Squared sums too: the noise estimate of the reduced film (8 bytes a pixel more
            # in the reduction).
            self.local = Renderer(scene.transfer, camera=camera, size=tuple(view["size"]),
                                  threads=scene.threads, estimate_noise=True)
        if done == 0:
            self.local.reset(scene.transfer, camera=camera, size=tuple(view["size"]),
                             background=scene.background, shading=scene.shading,
                             projection=scene.projection, surfaces=self.surfaces)
        for part in self.sets:
            lo, hi = max(part.first_member, done), min(part.members.stop, end)
            self.local.add(part, range(lo, max(lo, hi)))
        self._reduce(self.local, target)

    def still(self, view: dict, target=None) -> None:
        """Collective: every member held drawn by its rank into a film of ``view``'s size (a
        PNG larger than the view), summed into ``target`` (rank 0's renderer of that size)."""
        from ..camera import Camera
        from ..scene import Scene

        scene = Scene.from_dict(view["scene"])
        r = Renderer(scene.transfer, camera=Camera.from_dict(view["camera"]),
                     size=tuple(view["size"]), background=scene.background, shading=scene.shading,
                     projection=scene.projection, threads=scene.threads, surfaces=self.surfaces)
        r.prepare(self.sets[0])
        for part in self.sets:
            r.add(part)
        self._reduce(r, target)

    def _reduce(self, renderer, target) -> None:
        reduce_films(renderer, self.comm, target)


def serve_worker(parts, comm) -> None:
    """The loop of the ranks other than 0 under `mpiexec pbvr view`: do what rank 0 asks. A
    pbvr error in a step (a bad setting on the page: a constant field without a range, say)
    is the same on every rank, decided by the reduced values or agreed (:func:`agreed`):
    rank 0 shows it on the page and the ranks wait for the next step; any other error ends
    every rank."""
    from ..errors import PbvrError

    state = RankState(parts, comm)
    steps = {"sample": state.sample, "surfaces": state.make_surfaces, "draw": state.draw,
             "still": state.still, "load": state.load}
    while True:
        cmd = comm.bcast(None, root=0)
        if cmd[0] == "stop":
            return
        try:
            steps[cmd[0]](*cmd[1:])
        except PbvrError:
            continue
