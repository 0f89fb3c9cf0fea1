"""The server against an OpenAPI fuzzer (schemathesis), every check on, a fixed seed and budget.

The app's own OpenAPI document drives schemathesis over real HTTP (uvicorn in a thread), with
the API token configured and sent, so the state-changing routes are exercised too.  The data
dir holds a seeded run (kept frames, estimates) with one label, so the run, frame and label
routes find something to answer with.  Every check of schemathesis runs: no 5xx, responses,
status codes, content types and headers as the document declares them, schema-valid requests
accepted and invalid ones refused.  Cases it found are kept as plain tests in
``test_bad_inputs.py``.

Budget: ``FUZZ_EXAMPLES`` generated cases per operation and phase, seed ``FUZZ_SEED``; it
fits the default suite (about a minute here).
"""

from __future__ import annotations

import os
from collections import Counter
from pathlib import Path

import httpx
import pytest

schemathesis = pytest.importorskip("schemathesis")

from groundgazer.floor import default_floor  # noqa: E402
from server.settings import Settings  # noqa: E402
from server.testing import (  # noqa: E402
    FakeSource,
    ServerThread,
    fake_app,
    fake_source_factory,
    small_rig,
    write_rig_and_floor,
)
from tests.server.seeding import seed_run_into  # noqa: E402

TOKEN = "fuzz-token"
FUZZ_SEED = int(os.environ.get("GG_FUZZ_SEED", "20260101"))
FUZZ_EXAMPLES = int(os.environ.get("GG_FUZZ_EXAMPLES", "12"))


def fuzz_sources(spec: str, **kwargs):
    """The fake sources; ``sim`` is a short fake drive (the real simulator renders for seconds)."""
    if spec == "sim" or spec.startswith("sim:"):
        source = FakeSource(3)
        source.rig, source.floor = small_rig(), default_floor()  # as the simulator brings its own
        return source
    return fake_source_factory(spec, **kwargs)


class FuzzedServer:
    def __init__(self, tmp_path):
        inputs = tmp_path / "inputs"
        write_rig_and_floor(inputs)
        self.app = fuzz_app(tmp_path / "data", inputs)
        self.thread = ServerThread(self.app)

    def __enter__(self) -> FuzzedServer:
        self.url = self.thread.__enter__()
        settings: Settings = self.app.state.settings
        self.seeded = seed_run_into(settings, self.app.state.engine)
        frame = self.seeded.kept[1]
        response = httpx.post(
            f"{self.url}/api/runs/{self.seeded.run_id}/frames/{frame}/labels",
            json=self.seeded.body(frame, "ana"),
            headers={"Authorization": f"Bearer {TOKEN}"},
        )
        response.raise_for_status()
        return self

    def __exit__(self, *exc) -> None:
        self.thread.__exit__(*exc)


@pytest.fixture(scope="module")
def fuzzed_server(tmp_path_factory):
    with FuzzedServer(tmp_path_factory.mktemp("fuzz")) as server:
        yield server


def fuzz_app(data_dir, inputs):
    return fake_app(
        data_dir,
        api_token=TOKEN,
        allowed_roots=[inputs],
        max_active_runs=2,
        source_factory=fuzz_sources,
    )


# The document of an app like the one served (made, not started: no data dir is touched).
# (schemathesis.pytest.from_fixture would read it from the fixture, but does not run on pytest 9.)
ACCEPTED = ["2xx", "400", "401", "403", "404", "409", "429"]
_DOCUMENT = fuzz_app(Path("unused-data"), Path("unused-inputs")).openapi()
CONFIG = schemathesis.Config.from_dict(
    {
        "seed": FUZZ_SEED,
        "headers": {"Authorization": f"Bearer {TOKEN}"},
        "generation": {"max-examples": FUZZ_EXAMPLES, "database": "none"},
        "suppress-health-check": ["all"],
        # A schema-valid request is never a 422 (the document states the whole syntax), but
        # may be a 400 whose reason is its meaning: a path that does not exist, bytes that are
        # not an image, a time range that ends before it starts.
        "checks": {"positive_data_acceptance": {"expected-statuses": ACCEPTED}},
        # Clicks are refused by their geometry with a 422 and the field at fault (documented in
        # docs/labeling.md): three corners of one square cannot be stated in a JSON Schema.
        "operations": [
            {
                "include-tag": "labels",
                "include-method-regex": "^(POST|PUT)$",
                "checks": {"positive_data_acceptance": {"expected-statuses": [*ACCEPTED, "422"]}},
            }
        ],
    }
)
schema = schemathesis.openapi.from_dict(_DOCUMENT, config=CONFIG)


ANSWERS: Counter[tuple[str, int]] = Counter()  # (operation, status) of every fuzzed request


@schema.parametrize()
def test_the_fuzzer_finds_no_server_error_and_no_schema_violation(case, fuzzed_server):
    response = case.call_and_validate(base_url=fuzzed_server.url)
    ANSWERS[(f"{case.method} {case.path}", response.status_code)] += 1


def test_the_fuzzer_got_through_to_the_writes():
    """The token is sent, so state-changing routes answered with success, not only 401."""
    if not ANSWERS:
        pytest.skip("run with the fuzz cases above")
    succeeded = {op for (op, code), n in ANSWERS.items() if 200 <= code < 300}
    assert "POST /api/runs" in succeeded  # the document's example starts a run
    assert {"POST /api/runs/{run_id}/stop", "DELETE /api/runs/{run_id}"} & succeeded
    assert not [key for key in ANSWERS if key[1] >= 500]
    assert not [key for key in ANSWERS if key[1] == 401]
