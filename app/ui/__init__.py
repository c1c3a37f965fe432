"""The labelling app in the browser (viser): canvas, tools, suggestions, dashboard, map.

`start_ui(data_dir, port=0) -> UI` starts the viser server on 127.0.0.1 (the HTTP server's
authenticating proxy is the only way in from outside). viser is imported only when the UI
starts, so the geometry and the session logic stay importable without it.
"""
from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from app.ui.server import UI


def start_ui(data_dir: str | Path, *, port: int = 0, **options) -> "UI":
    """Start the labelling UI over the store in `data_dir`; returns a handle with `.port`, `.stop()`."""
    from app.ui.server import UI

    return UI.start(data_dir, port=port, **options)


__all__ = ["start_ui"]
