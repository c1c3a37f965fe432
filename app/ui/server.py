"""The viser server of the labelling UI: one per data directory, one `ClientView` per tab."""
from __future__ import annotations

import contextlib
import io
import logging
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import viser

from storage import Store
from app.ui.suggestions import Suggester
from app.ui.view import ClientView

log = logging.getLogger(__name__)

DASHBOARD_REFRESH_S = 2.0


@dataclass
class UI:
    """A running labelling UI: `.port` (on 127.0.0.1), `.stop()`."""

    server: viser.ViserServer
    store: Store
    suggester: Suggester
    default_environment: str | None = None
    views: dict[int, ClientView] = field(default_factory=dict)
    # Every store write of every tab, in order, off viser's event loop (a slow disk must not
    # delay the next frame); the tab redraws when its write is done.
    writer: ThreadPoolExecutor = field(default_factory=lambda: ThreadPoolExecutor(
        max_workers=1, thread_name_prefix="doorqual-ui-writer"))

    @classmethod
    def start(cls, data_dir: str | Path, *, port: int = 0, model_path: str | Path | None = None,
              environment: str | None = None, host: str = "127.0.0.1",
              suggestions: bool = True, on_the_fly: bool = True) -> "UI":
        """Serve the store in `data_dir`; `model_path` makes suggestions when none are stored
        (default: the shipped general detector); `on_the_fly=False` shows only the pre-labels
        that `prelabel` jobs stored (no model runs in the UI); `suggestions=False` shows none."""
        store = Store.open(data_dir)
        # viser prints a banner with its own address even when not verbose; that port is the
        # unauthenticated back door behind `doorqual serve`'s proxy, so nobody should see it.
        with contextlib.redirect_stdout(io.StringIO()):
            server = viser.ViserServer(host=host, port=port, verbose=False)
        server.scene.set_up_direction("-y")
        server.scene.world_axes.visible = False
        ui = cls(server, store, Suggester(store, model_path, enabled=suggestions, on_the_fly=on_the_fly), environment)
        server.on_client_connect(ui._connect)
        server.on_client_disconnect(ui._disconnect)
        ui._stop = threading.Event()
        ui._refresher = threading.Thread(target=ui._refresh_dashboards, name="doorqual-ui-dashboard",
                                         daemon=True)
        ui._refresher.start()
        return ui

    @property
    def port(self) -> int:
        return self.server.get_port()

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}/"

    def stop(self) -> None:
        self._stop.set()
        for view in list(self.views.values()):
            view.close()
        self.writer.shutdown(wait=True)  # the last saves and label times reach the store
        self.suggester.close()
        with contextlib.redirect_stdout(io.StringIO()):   # "(viser) Server stopped"
            self.server.stop()

    def _connect(self, client: viser.ClientHandle) -> None:
        view = ClientView(self, client)
        self.views[client.client_id] = view
        view.start()

    def _disconnect(self, client: viser.ClientHandle) -> None:
        view = self.views.pop(client.client_id, None)
        if view is not None:
            view.close()

    def _refresh_dashboards(self) -> None:
        while not self._stop.wait(DASHBOARD_REFRESH_S):
            for view in list(self.views.values()):
                try:
                    view.dashboard.refresh()
                except Exception:  # one tab's failure must not stop the others' refresh
                    log.exception("dashboard refresh failed")
