"""Labelling UI latency, measured in a real headless Chromium (software WebGL on this machine).

- key press -> next capture shown (p50 / p95): from the key event to the new capture's panel
  text in the DOM plus two animation frames (the frame with the new picture has been drawn);
- click -> box shown: the second corner's click to the box count on screen (+ two frames);
- save round trip: a status key -> saved in SQLite (writer thread) -> the new saved version on
  screen (+ two frames);
- ours runs as `doorqual serve` does: when the shipped general detector is there, its
  suggestions for each capture are computed in a background thread while the bench labels;
- the peer, in the same browser and run: a bare viser app that only swaps the picture and a
  counter on the same key (no store, no session). The ratio ours / peer is our overhead.

Run: `.venv/bin/python -m bench.ui [--next 20] [--boxes 8] [--gap 1.0]` (about two minutes).
Target: next-capture p95 < 300 ms.
"""
from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("MUJOCO_GL", "osmesa")

from app.ui.suggestions import shipped_model_path  # noqa: E402
from bench._common import DOOR_SCENE_SIZE, door_scene, machine  # noqa: E402
from bench.browser import browser_page  # noqa: E402

W, H = DOOR_SCENE_SIZE

# A technician looks at each capture before the next key; the pause also keeps one
# measurement from overlapping the next.
GAP_S = float(os.environ.get("BENCH_UI_GAP_S", 1.0))

ARM = """(pattern) => {
  window.__done = new Promise((resolve) => {
    const re = new RegExp(pattern);
    const finish = () => requestAnimationFrame(() => requestAnimationFrame(
        () => resolve(performance.now() - window.__t0)));
    const observer = new MutationObserver(() => {
      if (re.test(document.body.textContent)) { observer.disconnect(); finish(); }
    });
    observer.observe(document.body, {subtree: true, childList: true, characterData: true});
  });
}"""


def timed(page, pattern: str, act) -> float:
    """Milliseconds from `act()` until the page text matches `pattern` and two frames passed."""
    page.evaluate(ARM, pattern)
    page.evaluate("window.__t0 = performance.now()")
    act()
    ms = float(page.evaluate("Promise.race([window.__done, new Promise(r => setTimeout(() => r(-1), 15000))])"))
    if ms < 0:
        raise RuntimeError(f"the page never showed {pattern!r}: {page.inner_text('body')[:400]!r}")
    return ms


def pct(values, q):
    return float(np.percentile(np.asarray(values), q))


def bench_ours(n_next: int, n_boxes: int, gap_s: float = GAP_S) -> dict:
    from app.ui import start_ui
    from storage import Store

    with tempfile.TemporaryDirectory() as tmp:
        store = Store.open(Path(tmp) / "data")
        env = store.create_environment("bench", seed=1)
        for i in range(n_next + 2):
            store.add_capture(env.id, door_scene(i), robot="bench")
        ui = start_ui(store.data_dir)
        try:
            with browser_page(ui.url) as tech:
                tech.sign_in("bench")
                tech.wait_text(r"Capture 1 / ")
                time.sleep(2.0)
                nxt, click, save = [], [], []
                for k in range(2, n_next + 2):
                    nxt.append(timed(tech.page, rf"Capture {k} / ", lambda: tech.press("n")))
                    time.sleep(gap_s)
                for b in range(1, n_boxes + 1):
                    x = 20 + 55 * (b - 1)
                    # Shift: a corner even inside a suggestion (the shipped detector's dashed boxes)
                    tech.click_pixel(x, 100, W, H, shift=True)
                    tech.wait_text("click the opposite corner")
                    x2, y2 = tech.screen_of_pixel(x + 40, 300, W, H)
                    tech.page.mouse.move(round(x2), round(y2))
                    tech.settle()

                    def press_release():
                        tech.page.mouse.down()
                        tech.page.mouse.up()
                    click.append(timed(tech.page, rf"Boxes: {b} ", press_release))
                    # each box is two saves (drawn, then its status changed): wait for the first
                    version = 2 * b - 1
                    tech.wait_text(rf"saved v{version}\b")
                    # the status key: shown at once, then saved by the writer thread, then
                    # the saved version is on screen
                    save.append(timed(tech.page, rf"saved v{version + 1}(?!\d)",
                                      lambda: tech.press("2" if b % 2 else "1")))
        finally:
            ui.stop()
    return {"next": nxt, "click": click, "save": save}


def bench_peer(n_next: int, gap_s: float = GAP_S) -> list[float]:
    """A bare viser app: key N swaps the picture and a counter, nothing else."""
    import viser
    from PIL import Image
    import io

    images = [np.asarray(Image.open(io.BytesIO(door_scene(i))).convert("RGB")) for i in range(n_next + 2)]
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    server.scene.set_up_direction("-y")

    @server.on_client_connect
    def _(client):
        state = {"k": 1}
        client.gui.main_panel.dock_right()
        image = client.scene.add_image("/capture", images[0], 1.0, H / W, format="jpeg", jpeg_quality=90)
        text = client.gui.add_markdown("Capture 1 / peer")
        client.camera.position = (0.0, 0.0, -1.0)
        client.camera.look_at = (0.0, 0.0, 0.0)
        command = client.gui.add_command("Next", hotkey="N")

        @command.on_trigger
        async def _(_event):
            state["k"] += 1
            with client.atomic():
                image.image = images[state["k"] % len(images)]
                text.content = f"Capture {state['k']} / peer"

    try:
        with browser_page(f"http://127.0.0.1:{server.get_port()}/") as tech:
            tech.wait_text(r"Capture 1 / peer")
            time.sleep(2.0)
            out = []
            for k in range(2, n_next + 2):
                out.append(timed(tech.page, rf"Capture {k} / peer", lambda: tech.press("n")))
                time.sleep(gap_s)
            return out
    finally:
        server.stop()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--next", type=int, default=int(os.environ.get("BENCH_UI_NEXT", 20)),
                        help="key presses to the next capture, timed in ours and in the peer")
    parser.add_argument("--boxes", type=int, default=int(os.environ.get("BENCH_UI_BOXES", 8)),
                        help="boxes drawn and saved, timed")
    parser.add_argument("--gap", type=float, default=GAP_S, help="seconds between two next-capture keys")
    args = parser.parse_args()
    n_next, n_boxes = args.next, args.boxes
    ours = bench_ours(n_next, n_boxes, args.gap)
    peer = bench_peer(n_next, args.gap)
    suggestions = "with" if shipped_model_path() else "without"
    print(f"machine: {machine(f'Chromium software WebGL (headless), {suggestions} the shipped detector')}")
    for name, values in (("key -> next capture shown", ours["next"]),
                         ("click -> box shown", ours["click"]),
                         ("status key -> saved, version shown", ours["save"]),
                         ("peer: bare viser image swap", peer)):
        print(f"{name:32s} p50 {pct(values, 50):7.1f} ms   p95 {pct(values, 95):7.1f} ms   (n={len(values)})")
    ratio = pct(ours["next"], 95) / pct(peer, 95)
    print(f"ratio next-capture p95 ours / peer: {ratio:.2f}   target p95 < 300 ms: "
          f"{'met' if pct(ours['next'], 95) < 300 else 'NOT met'}")


if __name__ == "__main__":
    main()
