"""The viser debugger: `serve(state, ...)` opens it on an `AppState` (app.state). The page's parts are
the server (`Viewer`, the actions), the GUI, the scene (one draw function per layer), the panels'
texts, the workers (re-solve, player) and the drawing helpers."""

from app.viewer.server import Viewer, serve
from app.viewer.serving import open_server, server_url

__all__ = ["Viewer", "open_server", "serve", "server_url"]
