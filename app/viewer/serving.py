"""The viser server the page is drawn on, its address, and a session file's title and description:
what the viewer and `slamscope app` need before a viewer exists."""

from __future__ import annotations

from pathlib import Path

import viser

from app.session import read_session
from slam.core.errors import InputError


def open_server(host: str, port: int) -> viser.ViserServer:
    """The viser server the viewer draws on (made before the viewer where the page is to answer while the
    app prepares: `slamscope app`)."""
    server = viser.ViserServer(host=host, port=port, label="slamscope", verbose=False)
    server.scene.set_up_direction("+z")
    return server


def server_url(server: viser.ViserServer) -> str:
    """The address to open on this machine (loopback for a server on every interface; an IPv6 address
    in brackets)."""
    host = {"0.0.0.0": "127.0.0.1", "": "127.0.0.1", "::": "::1"}.get(server.get_host(), server.get_host())
    return f"http://{f'[{host}]' if ':' in host else host}:{server.get_port()}"


def session_meta(session_file: Path | None) -> tuple[str, str]:
    """A session file's title and description ("" and "" for none, or one that cannot be read)."""
    if session_file is None:
        return "", ""
    try:
        session = read_session(session_file)
    except InputError:
        return "", ""
    return session.title, session.description
