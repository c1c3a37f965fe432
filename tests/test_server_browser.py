"""A real Chromium through the server: sent to the login page, logs in, and the viser client
loads and talks to viser over the proxied websocket; the session cookie is out of JS's reach."""
from __future__ import annotations

import pytest
import viser

from app.server import create_app
from storage.accounts import Accounts
from bench import browser
from tests.server_support import LiveServer

pytestmark = [pytest.mark.e2e, pytest.mark.slow]


@pytest.fixture()
def site(tmp_path):
    if not browser.available():
        pytest.skip("needs Debian chromium and Python playwright (make test installs both)")
    ui = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    clicks: list[int] = []

    @ui.on_client_connect
    def _(client):
        client.gui.add_markdown("proxied viser is here")
        button = client.gui.add_button("Press me")
        button.on_click(lambda _: clicks.append(1))

    app = create_app(tmp_path / "data", ui_port=ui.get_port())
    Accounts(app.state.store).add_user("ana", "correct horse")
    live = LiveServer(app).start()
    yield live.url, clicks
    live.stop()
    ui.stop()
    app.state.store.close()


def test_login_then_the_ui_works_through_the_proxy(site):
    url, clicks = site
    with browser.browser_page(url + "/") as technician:
        page = technician.page
        page.wait_for_url("**/login?next=%2F", timeout=20_000)
        page.fill("#name", "ana")
        page.fill("#password", "wrong password")
        page.click("button[type=submit]")
        technician.wait_text("wrong user name or password")
        page.fill("#name", "ana")
        page.fill("#password", "correct horse")
        page.click("button[type=submit]")
        technician.wait_text("proxied viser is here", timeout_s=40)  # came over the websocket
        page.get_by_role("button", name="Press me").click()
        for _ in range(100):
            if clicks:
                break
            page.wait_for_timeout(100)
        assert clicks == [1]  # and the browser's message went back to viser
        assert "doorqual_session" not in page.evaluate("document.cookie")  # HttpOnly
