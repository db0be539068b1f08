"""The interactive level-of-detail viewer (``pbvr view``), served to the browser by trame.

:class:`.engine.ViewEngine` holds the particles, the renderer and the level of detail;
:class:`.app.ViewerApp` is the web app around it. trame, trame-rca and trame-vuetify come with
``pip install pbvr[view]`` (make installs them).
"""

from __future__ import annotations

import itertools


def serve(scene, mesh=None, *, host: str = "127.0.0.1", port: int = 0, open_browser: bool = True,
          token: str | None = None, on_url=None, interactive_members: int | None = None,
          engine_factory=None) -> None:
    """Serve ``scene`` (a :class:`pbvr.scene.Scene`) until interrupted."""
    from .app import ViewerApp

    ViewerApp(scene, mesh, token=token, interactive_members=interactive_members,
              engine_factory=engine_factory).start(host=host, port=port, open_browser=open_browser,
                                              on_url=on_url)


_SHOWN = []
_COUNTER = itertools.count()


def show(source=None, field: str | None = None, *, width: int = 960, height: int = 600,
         **options):
    """The viewer inline in a Jupyter notebook: serves it from this kernel (127.0.0.1, a
    random port and token) and returns an IFrame of it (the URL where IPython is missing).

    ``source``: a :class:`pbvr.Mesh`, a path, a :class:`pbvr.scene.Scene` or None (the
    built-in sample); ``options`` are :class:`pbvr.scene.Scene` fields (``opacity``,
    ``colormap``, ``repetitions``, ...). A second call replaces the first viewer.
    """
    from ..mesh import Mesh
    from ..scene import Scene
    from .app import ViewerApp

    mesh = source if isinstance(source, Mesh) else None
    if isinstance(source, Scene):
        scene = source.replace(**options) if options else source
    else:
        path = None if source is None or mesh is not None else str(source)
        scene = Scene(input=path, field=field, **options)
    while _SHOWN:
        _SHOWN.pop().stop()
    # A trame server of its own name each time (trame keeps servers by name).
    app = ViewerApp(scene, mesh if mesh is not None else scene.load_mesh(),
                    name=f"pbvr-show-{next(_COUNTER)}")
    url = app.start_in_thread()
    _SHOWN.append(app)
    try:
        from IPython.display import IFrame
    except ImportError:
        return url
    return IFrame(url, width=width, height=height)
