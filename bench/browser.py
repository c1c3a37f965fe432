"""A real headless Chromium driving the viser UI (Debian chromium + Python playwright).

Never `playwright install`: the Debian browser is used through `executable_path`. Software
WebGL renders a few frames a second (fewer on a busy machine), so every pointer action moves
first, waits until the page has drawn two frames since, then presses: a press before the page
has drawn a frame with the pointer in place can land on nothing.
"""
from __future__ import annotations

import os
import re
import shutil
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

CHROMIUM = os.environ.get("DOORQUAL_CHROMIUM", "/usr/bin/chromium")
FLAGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]
VIEWPORT = {"width": 1280, "height": 800}
SETTLE_S = 0.3
FRAMES_TIMEOUT_MS = 10_000
# Resolves once the page has drawn two frames (or after the timeout, so a page that stopped
# drawing fails on what it shows, not here).
TWO_FRAMES = f"""() => new Promise(done => {{
    setTimeout(done, {FRAMES_TIMEOUT_MS});
    requestAnimationFrame(() => requestAnimationFrame(() => done()));
}})"""
ARTIFACTS = Path(__file__).resolve().parents[1] / "test-artifacts"


def available() -> bool:
    try:
        import playwright  # noqa: F401
    except ImportError:
        return False
    return Path(CHROMIUM).exists()


@contextmanager
def browsers(url: str, count: int = 1):
    """`count` Chromium processes (one page each, fresh profiles) on `url`: a list of Technicians."""
    from playwright.sync_api import sync_playwright

    profiles = [tempfile.mkdtemp(prefix="doorqual-chromium-") for _ in range(count)]
    with sync_playwright() as pw:
        contexts = []
        try:
            for profile in profiles:
                contexts.append(pw.chromium.launch_persistent_context(
                    profile, executable_path=CHROMIUM, headless=True, args=FLAGS, viewport=VIEWPORT))
            technicians = []
            for context in contexts:
                page = context.pages[0] if context.pages else context.new_page()
                page.goto(url)
                technicians.append(Technician(page))
            yield technicians
        finally:
            for context in contexts:
                context.close()
            for profile in profiles:
                shutil.rmtree(profile, ignore_errors=True)


@contextmanager
def browser_page(url: str):
    """One Chromium, one page on `url`, a fresh profile: the Technician using it."""
    with browsers(url, 1) as (technician,):
        yield technician


class Technician:
    """High-level actions in the labelling page, counting clicks and keys as a person would."""

    def __init__(self, page) -> None:
        self.page = page
        self.clicks = 0
        self.keys = 0

    # -------------------------------------------------------------- waiting
    def wait_text(self, pattern: str, timeout_s: float = 20.0) -> str:
        """Wait until the page text matches the regex `pattern`; returns the match."""
        deadline = time.time() + timeout_s
        regex = re.compile(pattern)
        while time.time() < deadline:
            match = regex.search(self.page.inner_text("body"))
            if match:
                return match.group(0)
            time.sleep(0.05)
        raise AssertionError(f"page never showed {pattern!r}; it shows: "
                             f"{self.page.inner_text('body')[:600]!r}")

    def sign_in(self, name: str, by: str = "button") -> None:
        """Answer the name prompt (asked once per browser), with its button or with Enter."""
        dialog = self.page.get_by_role("dialog")
        dialog.locator("input").first.fill(name)
        if by == "enter":
            dialog.locator("input").first.press("Enter")
        else:
            dialog.get_by_role("button", name="Start labelling").click()

    def shot(self, name: str) -> Path:
        ARTIFACTS.mkdir(exist_ok=True)
        path = ARTIFACTS / f"{name}.png"
        self.page.screenshot(path=str(path))
        return path

    def settle(self) -> None:
        """Let the page catch up with the pointer: a pause, then two drawn frames."""
        time.sleep(SETTLE_S)
        self.page.evaluate(TWO_FRAMES)

    # -------------------------------------------------------------- the canvas
    def canvas_box(self) -> dict:
        return self.page.locator("canvas").first.bounding_box()

    def screen_of_pixel(self, u: float, v: float, width: int, height: int) -> tuple[float, float]:
        """Where pixel (u, v) of a `width` x `height` capture is on screen: the image is centred
        and letterboxed with a 2 % margin (app.ui.geometry.camera_distance)."""
        c = self.canvas_box()
        scale = min(c["width"] / width, c["height"] / height) / 1.02
        return (c["x"] + c["width"] / 2 + (u - width / 2) * scale,
                c["y"] + c["height"] / 2 + (v - height / 2) * scale)

    def pixel_of_screen(self, x: float, y: float, width: int, height: int) -> tuple[float, float]:
        c = self.canvas_box()
        scale = min(c["width"] / width, c["height"] / height) / 1.02
        return ((x - c["x"] - c["width"] / 2) / scale + width / 2,
                (y - c["y"] - c["height"] / 2) / scale + height / 2)

    def close_toasts(self) -> None:
        """Close the notifications (the software-WebGL one covers the canvas's top-left)."""
        for button in self.page.locator(".mantine-Notification-root button").all():
            try:
                button.click(timeout=2000)
            except Exception:  # already closing: nothing to do
                pass

    def click_pixel(self, u: float, v: float, width: int, height: int, *,
                    shift: bool = False, alt: bool = False) -> tuple[float, float]:
        """Click pixel (u, v) of the capture (Shift held: always a box corner; Alt held: the
        other status); returns the screen point clicked."""
        x, y = self.screen_of_pixel(u, v, width, height)
        x, y = round(x), round(y)  # the mouse lands on whole CSS pixels
        self.page.mouse.move(x, y)
        self.settle()
        held = [k for k, on in (("Shift", shift), ("Alt", alt)) if on]
        for key in held:
            self.page.keyboard.down(key)
        self.page.mouse.down()
        self.page.mouse.up()
        for key in held:
            self.page.keyboard.up(key)
        self.clicks += 1
        return x, y

    def drag_pixels(self, a: tuple[float, float], b: tuple[float, float], width: int, height: int) -> None:
        (x1, y1), (x2, y2) = self.screen_of_pixel(*a, width, height), self.screen_of_pixel(*b, width, height)
        self.page.mouse.move(x1, y1)
        self.settle()
        self.page.mouse.down()
        for k in range(1, 9):
            self.page.mouse.move(x1 + (x2 - x1) * k / 8, y1 + (y2 - y1) * k / 8)
            time.sleep(0.06)
        self.settle()
        self.page.mouse.up()
        self.clicks += 1

    def press(self, key: str) -> None:
        """A key as the technician presses it, e.g. "2", "n", "Control+z", "Enter"."""
        self.page.keyboard.press(key)
        self.keys += 1

    def button(self, name: str) -> None:
        self.page.get_by_role("button", name=name, exact=True).click()
        self.clicks += 1
