"""The web viewer (`igslam view RUN_DIR`, `igslam run --viewer`): a viser page of a run.

Modules: `scene` (what is shown, as plain arrays; no viser), `page` (the viser page),
`server` (starting the server, its address), `render` (the map rendered from a keyframe's
pose), `run_dir` (a finished run directory read for the page), `live` (the hook of
`igslam run --viewer`). Only `page` and `server` import viser, which is an optional extra:
`require_viser` says how to install it.
"""

from __future__ import annotations

import importlib.util

from igslam_jax.errors import UserError

DEFAULT_PORT = 8080


def require_viser() -> None:
    """Raise a one-line `UserError` saying how to install viser when it is missing."""
    if importlib.util.find_spec("viser") is None:
        raise UserError(
            'the viewer needs viser, which is not installed: pip install -e ".[viewer]"'
        )
