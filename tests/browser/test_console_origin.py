"""In headless Chromium: a page from another origin cannot open the console's websocket; the
console's own page works and sends nothing the edge drops."""

from __future__ import annotations

import http.server
import threading
from collections.abc import Iterator

import pytest
import viser
from browser_helpers import unlock, wait_for
from playwright.sync_api import expect

pytestmark = pytest.mark.browser

#: The attacker's page: connect to the console and press Start if the socket ever opens.
PAGE = """<!doctype html><html><body><script>
window.__result = "pending";
const ws = new WebSocket("ws://127.0.0.1:%(port)d/", ["viser-v%(version)s"]);
ws.onopen = () => { window.__result = "open"; };
ws.onclose = (e) => { if (window.__result !== "open") window.__result = "closed:" + e.code; };
</script></body></html>"""


@pytest.fixture
def foreign_site(console) -> Iterator[str]:
    """An HTTP server on another port of this machine serving the attacker's page."""
    body = (PAGE % {"port": console.port, "version": viser.__version__}).encode()

    class Handler(http.server.BaseHTTPRequestHandler):
        def do_GET(self) -> None:
            self.send_response(200)
            self.send_header("Content-Type", "text/html")
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, *args: object) -> None:
            pass

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield f"http://localhost:{server.server_address[1]}/"
    server.shutdown()
    server.server_close()
    thread.join(5)


def test_a_page_from_another_origin_is_refused_at_the_handshake(
    browser_context, console, fake_link, foreign_site
):
    page = browser_context.new_page()
    page.goto(foreign_site)
    page.wait_for_function("window.__result !== 'pending'", timeout=15_000)
    assert page.evaluate("window.__result").startswith("closed:")
    assert console.edge.counts.refused_handshakes >= 1
    assert console.server.get_clients() == {}
    assert fake_link.snapshot().run_state.value == "idle"
    page.close()


def test_the_consoles_own_page_sends_nothing_the_edge_drops(open_page, console):
    page = open_page()
    unlock(page)
    page.get_by_role("button", name="Start", exact=True).click()
    expect(page.locator("#hb-run-state")).not_to_have_attribute("data-state", "idle")
    wait_for(lambda: console.stats().commands_sent >= 1)
    counts = console.edge.counts
    assert counts.refused_handshakes == 0
    assert dict(counts.dropped_kinds) == {}
    assert counts.malformed == counts.rate_limited == counts.refused_widgets == 0
