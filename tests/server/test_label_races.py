"""One winner when requests race for one label, on SQLite and on PostgreSQL: edits and deletes
of the same version, however their reads and writes interleave (fixtures: tests/server/conftest.py).
"""

from __future__ import annotations

import threading

from sqlmodel import Session, select

from server import label_models
from server.label_models import Label, VersionConflict, delete_label
from tests.server.seeding import SeededRun


def post_label(client, seeded: SeededRun, frame: int, annotator: str) -> dict:
    response = client.post(
        f"/api/runs/{seeded.run_id}/frames/{frame}/labels", json=seeded.body(frame, annotator)
    )
    assert response.status_code == 201, response.text
    return response.json()["label"]


def history(client, label_id: int) -> list[tuple[int, str]]:
    rows = client.get(f"/api/labels/{label_id}/history").json()["data"]
    return [(row["version"], row["status"]) for row in rows]


def edited_body(seeded: SeededRun, frame: int) -> dict:
    body = seeded.body(frame, "ana")  # only the label's annotator may change it
    body["crosshair_px"][1] += 1.0
    return body


def test_an_edit_whose_label_is_deleted_after_it_read_it_loses(client, seeded, monkeypatch):
    frame = seeded.kept[1]
    first = post_label(client, seeded, frame, "ana")
    real_active_label = label_models.active_label
    deleted_meanwhile: list[int] = []

    def active_label_then_a_delete_commits(session, **key):
        current = real_active_label(session, **key)
        if not deleted_meanwhile:  # another tab deletes the label the edit has just read
            with Session(client.app.state.engine) as other:
                deleted_meanwhile.append(
                    delete_label(other, label=other.get(Label, first["id"])).id
                )
        return current

    monkeypatch.setattr(label_models, "active_label", active_label_then_a_delete_commits)
    edit = client.put(f"/api/labels/{first['id']}", json=edited_body(seeded, frame))
    assert deleted_meanwhile == [first["id"]]
    assert edit.status_code == 409 and "at the same time" in edit.json()["detail"]
    assert history(client, first["id"]) == [(1, "deleted")]  # the delete stands, alone


def test_a_delete_of_a_label_edited_after_it_was_read_loses(client, seeded):
    frame = seeded.kept[2]
    first = post_label(client, seeded, frame, "ana")
    with Session(client.app.state.engine) as stale:
        read_before_the_edit = stale.get(Label, first["id"])
        assert read_before_the_edit is not None
        edit = client.put(f"/api/labels/{first['id']}", json=edited_body(seeded, frame))
        assert edit.status_code == 200
        try:
            delete_label(stale, label=read_before_the_edit)
        except VersionConflict as conflict:
            assert conflict.current is not None and conflict.current.version == 2
        else:
            raise AssertionError("the stale delete won too")
    assert history(client, first["id"]) == [(1, "superseded"), (2, "active")]


def race(count: int, request) -> list[int]:
    """``request()`` from ``count`` threads released together; their status codes."""
    barrier = threading.Barrier(count)
    codes: list[int] = []

    def one() -> None:
        barrier.wait()
        codes.append(request().status_code)

    threads = [threading.Thread(target=one) for _ in range(count)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    return sorted(codes)


def test_tabs_racing_to_edit_one_version_leave_one_new_version(client, seeded):
    frame = seeded.kept[3]
    first = post_label(client, seeded, frame, "ana")
    body = {**edited_body(seeded, frame), "expected_version": 1}
    codes = race(4, lambda: client.put(f"/api/labels/{first['id']}", json=body))
    assert codes == [200, 409, 409, 409]
    assert history(client, first["id"]) == [(1, "superseded"), (2, "active")]


def test_an_edit_and_a_delete_racing_have_one_winner(client, seeded):
    frame = seeded.kept[4]
    first = post_label(client, seeded, frame, "ana")
    body = edited_body(seeded, frame)
    requests = iter(
        [
            lambda: client.put(f"/api/labels/{first['id']}", json=body),
            lambda: client.delete(f"/api/labels/{first['id']}", params={"annotator": "ana"}),
        ]
    )
    lock = threading.Lock()

    def next_request():
        with lock:
            request = next(requests)
        return request()

    codes = race(2, next_request)
    assert codes == [200, 409]  # whichever came first, never both
    outcome = history(client, first["id"])
    assert outcome in ([(1, "deleted")], [(1, "superseded"), (2, "active")])
    with Session(client.app.state.engine) as session:
        active = session.exec(
            select(Label).where(Label.frame == frame, Label.status == "active")
        ).all()
    assert len(active) == (0 if outcome == [(1, "deleted")] else 1)
