"""Starting the viewer's viser server, and where to point a browser (or an SSH tunnel)."""

from __future__ import annotations

import contextlib
import io
import socket

import viser

from igslam_jax.errors import UserError


def start_server(port: int, host: str = "127.0.0.1") -> viser.ViserServer:
    """A viser server on `host`:`port` (0 = any free port; a busy port moves to the next free
    one, as viser does).

    Raises:
        UserError: `port` is not in 0..65535.
    """
    if not 0 <= port <= 65535:
        raise UserError(f"--port: must be in 0..65535, got {port}")
    with contextlib.redirect_stdout(io.StringIO()):  # viser's banner: `address_lines` instead
        server = viser.ViserServer(host=host, port=port, verbose=False)
    server.gui.configure_theme(show_share_button=False, control_width="large")
    return server


def address_lines(port: int) -> list[str]:
    """The page's URL and the SSH forwarding hint for a server on this machine's `port`."""
    return [
        f"viewer: http://localhost:{port}",
        f"viewer: from another machine: ssh -N -L {port}:localhost:{port} "
        f"USER@{socket.gethostname()}, then open http://localhost:{port}",
    ]
