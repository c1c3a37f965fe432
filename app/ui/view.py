"""Everything one browser tab sees: the name prompt, the labelling tab, the dashboard, the map.

Browser events arrive as `async` viser callbacks, so they run in order on viser's event loop;
each becomes one `LabelSession` call followed by a redraw. Only the suggestion model runs on
another thread (it can take a while on a CPU) and its result is drawn when it arrives.
"""
from __future__ import annotations

import asyncio
import html
import logging
import re
from concurrent.futures import Executor
from typing import Protocol

import viser

from app.ui.canvas import Canvas
from app.ui.dashboard import Dashboard
from app.ui.keys import HELP_MARKDOWN, KEYMAP
from app.ui.mapview import MapView
from app.worker.training_sets import share_progress
from app.ui.session import QUARTER_ORDER, LabelSession
from app.ui.suggestions import Suggester, suggestion_source
from labeling import DoorStatus
from storage import Store
from vocabulary import ACTIVE, ORDERED_ROWS, PROTOCOL, TEST_QUARTER, TRAINING_QUARTERS

log = logging.getLogger(__name__)

NAME_KEY = "doorqual.technician"
# Kept in the browser like the name: a technician's way of working, not the environment's.
TIGHTEN_NEW_KEY = "doorqual.tighten_new"
NAME_RE = re.compile(r"^[\w .@'-]{1,60}$")


def quarter_trigger(quarter: int) -> str:
    """What completing `quarter` queues: the GD baseline for the test quarter, else the
    protocol's row that it completes (QD25 for quarter 1, QD50 for 2, QD75 for 3)."""
    if quarter == TEST_QUARTER:
        return "the GD baseline: the general detector is evaluated on it"
    row = next(r for r in ORDERED_ROWS[PROTOCOL] if max(TRAINING_QUARTERS[r]) == quarter)
    trained = TRAINING_QUARTERS[row]
    which = f"quarter {trained[0]}" if len(trained) == 1 else f"quarters {trained[0]}–{trained[-1]}"
    return f"{row}: fine-tune on {which}, evaluate on quarter {TEST_QUARTER}"


class RunningUI(Protocol):
    """What a tab's view takes from the running UI (app.ui.server.UI, which imports this module)."""

    server: viser.ViserServer
    store: Store
    suggester: Suggester
    default_environment: str | None
    writer: Executor


class ClientView:
    """The UI of one connected browser tab (a reload is a new tab: state lives in the store)."""

    def __init__(self, ui: "RunningUI", client: viser.ClientHandle) -> None:
        self.ui, self.client, self.store = ui, client, ui.store
        self.loop: asyncio.AbstractEventLoop = ui.server.get_event_loop()
        self.session: LabelSession | None = None
        self.author: str | None = None
        self._image_for: int | None = None  # capture id whose picture the canvas shows
        self._clickable = None
        self._suggesting: int | None = None  # capture id whose suggestions are being computed
        client.gui.configure_theme(show_share_button=False, dark_mode=False)
        client.gui.main_panel.dock_right()
        self.canvas = Canvas(client)
        self._build_gui()

    # ---------------------------------------------------------------- start-up
    def start(self) -> None:
        """Ask for the technician's name unless this browser already told us (thread pool)."""
        name = self._stored(NAME_KEY)
        if name is not None:  # a browser that kept the name may keep the setting (none: no second wait)
            self.tighten_new.value = self._stored(TIGHTEN_NEW_KEY) == "1"
        if name and NAME_RE.match(name):
            self._begin(name)
        else:
            self._ask_name()

    def _stored(self, key: str) -> str | None:
        """What this browser's localStorage holds under `key`; None when nothing or no answer."""
        try:
            return self.client.local_storage.get_item(key, timeout=5.0)
        except (RuntimeError, TimeoutError):
            return None

    def _ask_name(self, problem: str = "") -> None:
        modal = self.client.gui.add_modal("Who is labelling?")
        with modal:
            self.client.gui.add_markdown(
                "Your name is recorded as the author of your labels (asked once per browser)."
                + (f"\n\n**{html.escape(problem)}**" if problem else ""))
            # A form, so that Enter in the name field starts labelling as the button does.
            with self.client.gui.add_form(None) as form:
                field = self.client.gui.add_text("Name", initial_value="")
                button = self.client.gui.add_button("Start labelling")
        button.on_click(lambda _event: form.submit())

        @form.on_submit
        def _(_event) -> None:
            name = field.value.strip()
            modal.close()
            if not NAME_RE.match(name):
                self._ask_name("Use 1–60 letters, digits, spaces or . @ ' - (try again).")
                return
            self.client.local_storage.set_item(NAME_KEY, name)
            self._begin(name)

    def _begin(self, name: str) -> None:
        self.author = name
        self.who.content = f"Labelling as **{html.escape(name)}**"
        envs = self.store.environments()
        if not envs:
            self.info.content = "_No environment yet: import captures with `doorqual import`._"
            return
        names = [e.name for e in envs]
        self.env_menu.options = names
        preferred = self.ui.default_environment
        self.env_menu.value = preferred if preferred in names else names[0]
        self._open_environment(self.env_menu.value)

    def _open_environment(self, name: str) -> None:
        env = self.store.environment(name)
        if self.session is not None:
            self.session.leave()
        self.session = LabelSession(self.store, env.id, self.author, run_write=self._write)
        self.session.set_tighten_new(self.tighten_new.value)
        self.session.open(self.session.first_unlabelled())
        self.dashboard.env_id = env.id
        self.mapview.set_environment(env)
        self._after_action(new_capture=True)

    # ---------------------------------------------------------------- GUI
    def _build_gui(self) -> None:
        gui = self.client.gui
        self.who = gui.add_markdown("")
        self.env_menu = gui.add_dropdown("Environment", options=("—",))

        @self.env_menu.on_update
        def _(event) -> None:
            if event.client is not None and self.author and self.env_menu.value != "—":
                self._open_environment(self.env_menu.value)

        tabs = gui.add_tab_group()
        with tabs.add_tab("Label"):
            self.info = gui.add_markdown("Connecting…")
            self.model_line = gui.add_markdown("")
            self.box_line = gui.add_markdown("")
            buttons = gui.add_button_group("Go", ("Previous", "Next", "No doors"))
            buttons.on_click(self._on_nav_button)
            edit = gui.add_button_group("Edit", ("Closed", "Open", "Delete", "Tighten", "Undo", "Redo"))
            edit.on_click(self._on_edit_button)
            self.tighten_new = gui.add_checkbox(
                "Tighten new boxes", False,
                hint="Fit each box drawn or suggestion accepted to the door's edges (T: the selected "
                     "box); Ctrl+Z gives back the box as drawn")
            self.tighten_new.on_update(self._on_tighten_new)
            more = gui.add_button_group("Boxes", ("Accept all", "Done, next", "Copy previous", "Hide"))
            more.on_click(self._on_more_button)
            self.quarters = gui.add_markdown("")
            # In the labelling tab (viser cannot switch tabs from Python): a frustum click opens
            # its capture right here.
            with gui.add_folder("Map", expand_by_default=True):
                self.mapview = MapView(self.client, self.store, self.canvas, self._open_from_map)
            with gui.add_folder("Keys", expand_by_default=False):
                gui.add_markdown(HELP_MARKDOWN)
        with tabs.add_tab("Dashboard"):
            self.dashboard = Dashboard(self.client, self.store)
        for label, key, modifier, method, args in KEYMAP:
            command = gui.add_command(label, hotkey=key, modifier=modifier)
            command.on_trigger(self._key_handler(method, args))

    def _key_handler(self, method: str, args: tuple):
        async def handler(_event) -> None:
            self._act(method, *args)
        return handler

    async def _on_nav_button(self, event) -> None:
        self._act({"Previous": "previous", "Next": "next", "No doors": "no_doors"}[event.target.value])

    async def _on_edit_button(self, event) -> None:
        value = event.target.value
        if value in ("Closed", "Open"):
            self._act("set_status", DoorStatus.CLOSED if value == "Closed" else DoorStatus.OPEN)
        else:
            self._act({"Delete": "delete_selected", "Tighten": "tighten_selected", "Undo": "undo",
                       "Redo": "redo"}[value])

    async def _on_tighten_new(self, event) -> None:
        if event.client is None:  # set from here (the stored value), not by the technician
            return
        self.client.local_storage.set_item(TIGHTEN_NEW_KEY, "1" if self.tighten_new.value else "0")
        if self.session is not None:
            self.session.set_tighten_new(self.tighten_new.value)

    async def _on_more_button(self, event) -> None:
        self._act({"Accept all": "accept_all", "Done, next": "accept_all_and_next", "Copy previous": "copy_previous",
                   "Hide": "toggle_hidden"}[event.target.value])

    # ---------------------------------------------------------------- events
    def _act(self, method: str, *args, **kwargs) -> None:
        """Run one session action and redraw; a bad action becomes a notice, never a crash."""
        session = self.session
        if session is None or session.capture is None:
            return
        before = session.capture.id
        try:
            getattr(session, method)(*args, **kwargs)
        except Exception as error:  # shown to the technician; the store refused nothing silently
            log.exception("action %s failed", method)
            self.client.add_notification("Not done", str(error).splitlines()[0][:200],
                                         color="red", auto_close_seconds=8)
        self._after_action(new_capture=session.capture.id != before)

    def _click_handler(self, **how):
        """An image click at the ray's pixel: plain; `draw_only` (Shift: always a box corner);
        `flip` (Alt: flip a box's status, or accept a suggestion with the other status)."""
        async def handler(event) -> None:
            session = self.session
            if session is None or session.plane is None:
                return
            pixel = session.plane.ray_to_pixel(event.ray_origin, event.ray_direction)
            if pixel is not None:
                self._act("click", pixel[0], pixel[1], self.canvas.tolerance(), **how)
        return handler

    async def _on_drag(self, event) -> None:
        session = self.session
        if session is None or session.plane is None:
            return
        u, v = session.plane.world_to_pixel(event.end_position[0], event.end_position[1])
        if event.phase == "start":
            su, sv = session.plane.world_to_pixel(event.start_position[0], event.start_position[1])
            session.drag_start(su, sv, self.canvas.tolerance())
            session.drag_update(u, v)
            self._draw()
        elif event.phase == "update":
            session.drag_update(u, v)
            self._draw()
        else:
            self._act("drag_end", u, v)

    def _write(self, write):
        """Hand a store write to the UI's writer thread; show its outcome when it is done."""
        future = self.ui.writer.submit(write)
        future.add_done_callback(self._report_written)
        return future

    def _report_written(self, done) -> None:  # on the writer thread
        try:
            self.loop.call_soon_threadsafe(self._written, done)
        except RuntimeError:  # the UI is stopping and its loop is closed: nothing to redraw
            pass

    def _written(self, done) -> None:
        session = self.session
        if session is None or session.capture is None:
            return
        if done.exception() is not None:  # the store refused it: say so, nothing was half-written
            self.client.add_notification("Not saved", str(done.exception()).splitlines()[0][:200],
                                         color="red", auto_close_seconds=12)
        session.apply_writes()
        self._after_action(new_capture=False)

    def _open_from_map(self, capture_id: int) -> None:
        if self.session is not None:
            self._act("open_capture", capture_id)

    # ---------------------------------------------------------------- drawing
    def _after_action(self, *, new_capture: bool) -> None:
        session = self.session
        if session is None or session.capture is None:
            return
        cap = session.capture
        with self.client.atomic():
            if new_capture or self._image_for != cap.id:
                self._show_capture()
            self._draw()
            self._update_panel()
        for notice in session.notices:
            self.client.add_notification("Saved by someone else", notice, color="yellow",
                                         auto_close_seconds=12)
        session.notices.clear()

    def _show_capture(self) -> None:
        session = self.session
        cap = session.capture
        image = self.canvas.show_image(self.store.image(cap.id))
        if image is not self._clickable:  # a new node: viser forgets the old node's callbacks
            image.on_click(self._click_handler())
            image.on_click(modifier="shift")(self._click_handler(draw_only=True))
            image.on_click(modifier="alt")(self._click_handler(flip=True))
            image.on_drag(self._on_drag)
            self._clickable = image
        self._image_for = cap.id
        self._suggesting = cap.id
        self.ui.suggester.submit(cap, self._suggestions_ready)

    def _suggestions_ready(self, capture_id: int, model, suggestions) -> None:
        """From the suggestion thread: hand the result to the event loop, in order with clicks."""
        def apply() -> None:
            if self._suggesting == capture_id:
                self._suggesting = None
            session = self.session
            if session is None or session.capture is None or session.capture.id != capture_id:
                return
            session.set_suggestions(model, suggestions)
            self._draw()
            self._update_panel()
        self.loop.call_soon_threadsafe(apply)

    def _draw(self) -> None:
        s = self.session
        self.canvas.draw(s.boxes, selected=s.selected, suggestions=[x.box for x in s.suggestions],
                         first_corner=s.first_corner, preview=s.drag.preview if s.drag else None,
                         hidden=s.hidden)

    def _update_panel(self) -> None:
        s = self.session
        cap = s.capture
        state = {"labelled": "labelled ✓", "skipped": "skipped", "unlabelled": "not labelled yet"}
        quarter = f"{TEST_QUARTER} (test)" if cap.quarter == TEST_QUARTER else str(cap.quarter)
        order = " · active order" if s.label_order == ACTIVE else ""
        set_text(self.info, f"**Capture {s.position + 1} / {len(s.order)}** · id {cap.id} · "
                 f"quarter {quarter} · {state.get(cap.state, cap.state)} · saved v{cap.version}{order}")
        n_open = sum(1 for b in s.boxes if b.status == DoorStatus.OPEN)
        parts = [f"Boxes: {len(s.boxes)} ({n_open} open, {len(s.boxes) - n_open} closed)"]
        if s.selected is not None:
            parts.append(f"selected #{s.selected + 1} {s.boxes[s.selected].status.name.lower()}")
        if s.first_corner is not None:
            parts.append("click the opposite corner")
        if s.hidden:
            parts.append("boxes hidden (H)")
        set_text(self.box_line, " · ".join(parts))
        model = s.suggestion_model or self.ui.suggester.model_name or "none"
        if self._suggesting == s.capture.id:  # "0 suggestions" would tell the technician to draw
            set_text(self.model_line, f"Suggestions: computing with model `{model}` …")
        else:
            source = suggestion_source(self.store, s.environment_id, model)
            set_text(self.model_line, f"Suggestions: {len(s.suggestions)} from {source}"
                     + (" · Enter accepts all · Shift+Enter accepts and goes on" if s.suggestions else ""))
        set_text(self.quarters, share_panel(self.store, s.environment_id) if s.label_order == ACTIVE
                 else quarter_panel(self.store, s.environment_id))

    def close(self) -> None:
        if self.session is not None:
            self.session.leave()


def set_text(markdown, text: str) -> None:
    """Update a markdown widget only when its text changes (each update re-renders it)."""
    if markdown.content != text:
        markdown.content = text


def quarter_panel(store, env_id: int) -> str:
    """Per quarter, in protocol order: labelled / total, and what finishing it triggers."""
    counts = store.quarter_counts(env_id)
    lines = ["| quarter | labelled | when complete |", "|---|---|---|"]
    for q in QUARTER_ORDER:
        c = counts[q]
        done = c.labelled + c.skipped
        mark = " ✓" if c.complete else ""
        lines.append(f"| {q}{' (test)' if q == TEST_QUARTER else ''} | {done} / {c.total}{mark} | {quarter_trigger(q)} |")
    return "\n".join(lines)


def share_panel(store, env_id: int) -> str:
    """The active order's progress: the test quarter, then per share of the building the
    training captures labelled or skipped towards it, and what finishing it triggers."""
    test = store.quarter_counts(env_id)[TEST_QUARTER]
    mark = " ✓" if test.complete else ""
    lines = ["| labelled | done | when complete |", "|---|---|---|",
             f"| quarter {TEST_QUARTER} (test) | {test.labelled + test.skipped} / {test.total}{mark} | "
             f"{quarter_trigger(TEST_QUARTER)} |"]
    for fraction, done, needed in share_progress(store, env_id):
        mark = " ✓" if needed and done >= needed else ""
        lines.append(f"| QD{fraction} (active) | {done} / {needed}{mark} | fine-tune on the first {needed} training "
                     "captures labelled, evaluate on quarter 4 |")
    return "\n".join(lines)
