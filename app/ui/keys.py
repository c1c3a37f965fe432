"""The keyboard of the labelling canvas, as data: (label, key, modifier, action).

Conventions of the tools technicians know (LabelImg, CVAT, Label Studio): 1 / C closed, 2 / O open,
Delete / X delete, Ctrl+Z / Ctrl+Shift+Z undo / redo, Enter accepts the suggestions;
Shift+Enter submits the capture as it stands (like Label Studio's Submit) and goes on;
T tightens the selected box to the door's edges (`labeling.tighten`).
Next / previous are N / Space and P / Backspace: viser's camera owns the arrow keys and
W A S D Q E. Each action is the name of a `LabelSession` method and its arguments.
"""
from __future__ import annotations

from labeling import DoorStatus
from labeling.tighten import MAX_MOVE_PX

NUDGE_PX = 1.0
NUDGE_FAR_PX = 10.0

# (label shown in the command palette, key, modifier or None, session method, args)
KEYMAP: list[tuple[str, str, str | None, str, tuple]] = [
    ("Closed", "1", None, "set_status", (DoorStatus.CLOSED,)),
    ("Closed", "C", None, "set_status", (DoorStatus.CLOSED,)),
    ("Open", "2", None, "set_status", (DoorStatus.OPEN,)),
    ("Open", "O", None, "set_status", (DoorStatus.OPEN,)),
    ("Delete the selected box", "delete", None, "delete_selected", ()),
    ("Delete the selected box", "X", None, "delete_selected", ()),
    ("Tighten the selected box to the door's edges", "T", None, "tighten_selected", ()),
    ("Undo", "Z", "cmd/ctrl", "undo", ()),
    ("Redo", "Z", "cmd/ctrl+shift", "redo", ()),
    ("Hide / show the boxes", "H", None, "toggle_hidden", ()),
    ("Copy the previous capture's boxes", "V", None, "copy_previous", ()),
    ("Accept all suggestions", "enter", None, "accept_all", ()),
    ("Done: accept the suggestions left, next capture", "enter", "shift", "accept_all_and_next", ()),
    ("No doors here (saved, next)", "0", None, "no_doors", ()),
    ("Next capture", "N", None, "next", ()),
    ("Next capture", "space", None, "next", ()),
    ("Previous capture", "P", None, "previous", ()),
    ("Previous capture", "backspace", None, "previous", ()),
    ("Cancel the box being drawn", "escape", None, "cancel", ()),
    ("Move the box left", "J", None, "nudge", (-NUDGE_PX, 0.0)),
    ("Move the box right", "L", None, "nudge", (NUDGE_PX, 0.0)),
    ("Move the box up", "I", None, "nudge", (0.0, -NUDGE_PX)),
    ("Move the box down", "K", None, "nudge", (0.0, NUDGE_PX)),
    ("Move the box left 10 px", "J", "shift", "nudge", (-NUDGE_FAR_PX, 0.0)),
    ("Move the box right 10 px", "L", "shift", "nudge", (NUDGE_FAR_PX, 0.0)),
    ("Move the box up 10 px", "I", "shift", "nudge", (0.0, -NUDGE_FAR_PX)),
    ("Move the box down 10 px", "K", "shift", "nudge", (0.0, NUDGE_FAR_PX)),
]

HELP_MARKDOWN = f"""
**Draw**: click two corners (or drag; Shift+click on another box's outline) · **1/C** closed · **2/O** open · click an outline to
select (Alt+click: flip its status), drag it to move, drag a corner to resize · **Del/X** delete · **Ctrl+Z / Ctrl+Shift+Z**
undo / redo · **Enter** accept suggestions (or click one; Alt+click: with the other status;
drag its corner: accept and resize) · **Shift+Enter** done: accept the rest, next · **V** copy previous boxes ·
**T** tighten the selected box to the door's edges (each side moves {MAX_MOVE_PX:g} px at most; **Tighten new boxes**:
every box drawn or accepted) · **H** hide boxes · **0** no doors here · **N/Space** next · **P/Backspace** previous ·
**I J K L** nudge (Shift: 10 px) · **Esc** cancel
"""
