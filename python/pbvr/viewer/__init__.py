"""The interactive level-of-detail viewer (``pbvr view``), served to the browser by trame.

:class:`.engine.ViewEngine` holds the particles, the renderer and the level of detail;
:class:`.app.ViewerApp` is the web app around it. trame, trame-rca and trame-vuetify come with
``pip install pbvr[view]`` (make installs them).
"""

from __future__ import annotations


def serve(scene, mesh=None, *, host: str = "127.0.0.1", port: int = 0, open_browser: bool = True,
          token: str | None = None, on_url=None, interactive_members: int | None = None) -> None:
    """Serve ``scene`` (a :class:`pbvr.scene.Scene`) until interrupted."""
    from .app import ViewerApp

    ViewerApp(scene, mesh, token=token, interactive_members=interactive_members).start(host=host, port=port, open_browser=open_browser,
                                              on_url=on_url)
