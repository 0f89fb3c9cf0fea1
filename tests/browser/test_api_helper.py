"""The pages' one fetch helper (static/js/api.js) in chromium, against a server with an API token.

The token the dashboard's form stores is the one every page's requests carry; an HTTP error
comes back with the server's reason (``request``: as data, ``api``: as an ``ApiError``); an
unreachable server is status 0 with a sentence, not an exception.
"""

from __future__ import annotations

import pytest

from server.testing import free_port

pytestmark = pytest.mark.browser

TOKEN = "s3cret-token"

EXERCISE = """async ([unreachable]) => {
  const m = await import("/static/js/api.js");
  const body = { source: "fake:3" };
  const out = {};
  const saved = m.getToken();
  m.setToken("");
  out.without = await m.request("POST", "/api/runs", body);
  m.setToken("wrong");
  try { await m.api.post("/api/runs", body); } catch (e) { out.wrong = [e instanceof m.ApiError, e.status, e.message]; }
  m.setToken(saved);
  out.started = await m.api.post("/api/runs", body);
  try { await m.api.get("/api/runs/999"); } catch (e) { out.missing = [e instanceof m.ApiError, e.status, e.message]; }
  out.unreachable = await m.request("GET", unreachable);
  try { await m.api.get(unreachable); } catch (e) { out.unreachable_api = [e instanceof m.ApiError, e.status, e.message]; }
  return out;
}"""


def test_the_stored_token_is_sent_from_every_page_and_errors_carry_the_reason(
    make_live_server, page
):
    server = make_live_server(api_token=TOKEN, viser_enabled=False)
    page.goto(server.url + "/")
    page.click("details.advanced summary")
    page.fill("#token-input", TOKEN)
    page.dispatch_event("#token-input", "change")  # the dashboard stores it for every page
    page.goto(server.url + "/score")  # another page, the same helper
    out = page.evaluate(EXERCISE, [f"http://127.0.0.1:{free_port()}/api/runs"])

    without = out["without"]
    assert (without["ok"], without["status"]) == (False, 401)
    assert "token" in without["data"]["detail"]
    wrong = server.api(
        "POST", "/api/runs", json={"source": "fake:3"}, headers={"Authorization": "Bearer wrong"}
    )
    assert out["wrong"] == [True, 403, wrong.json()["detail"]]
    assert out["started"]["status"] == "running"  # the stored token was sent
    runs = server.api("GET", "/api/runs").json()
    assert runs["count"] == 1 and runs["data"][0]["id"] == out["started"]["id"]
    missing = server.api("GET", "/api/runs/999").json()["detail"]
    assert out["missing"] == [True, 404, missing]
    assert out["unreachable"] == {
        "ok": False,
        "status": 0,
        "statusText": "",
        "data": {"detail": "The server cannot be reached."},
    }
    assert out["unreachable_api"] == [True, 0, "The server cannot be reached."]
    # the browser logs failed loads (401, 403, 404, the closed port); nothing else may be
    unexpected = [
        e for e in page.gg_errors if "Failed to load resource" not in e and "CORS" not in e
    ]
    assert unexpected == []
