"""The OpenAPI schema is the API's contract (issue 24 item 8): every answer a route can give is
documented, with its body model, and schemathesis checks the live app against it with all its checks,
the response-conformance ones included (status code, content type, body schema, headers, no 5xx).

The app is the real one (``create_app`` on a real SQLite data directory, its middleware, the real
exporter thread), called in-process through schemathesis's ASGI transport: no sockets and no time
limits, so the run does not depend on the machine's speed.  Bounded and deterministic: Hypothesis
derandomised, at most ``EXAMPLES`` (100, ``FRAGLAB_OPENAPI_EXAMPLES``) generated cases per operation
besides the coverage phase's own (35 s on 2 cores at load 5).
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

pytest.importorskip("schemathesis")

import schemathesis  # noqa: E402
from fraglab.service.app import create_app  # noqa: E402
from fraglab.service.auth import read_token  # noqa: E402
from fraglab.service.config import Settings  # noqa: E402
from hypothesis import HealthCheck, settings  # noqa: E402

from tests.service_helpers import claim_loop, run_jobs  # noqa: E402

API = "/api/v1"
EXAMPLES = int(os.environ.get("FRAGLAB_OPENAPI_EXAMPLES", "100"))
BODY = {
    "thicknesses": [3.0],
    "velocities": [0.2, 0.3],
    "realisations": 2,
    "sample": {"L": 6.0},
    "impact": {"sound_speed": 1.5},
}
ALL_CHECKS = [
    "not_a_server_error",
    "status_code_conformance",
    "content_type_conformance",
    "response_schema_conformance",
    "response_headers_conformance",
    "negative_data_rejection",
    "positive_data_acceptance",
    "missing_required_header",
    "unsupported_method",
    "allow_header_conformance",
    "use_after_free",
    "ensure_resource_availability",
    "ignored_auth",
]


def _live():
    """The app on a fresh data dir holding 2 sweeps with (synthetic) results: ``(app, auth, ids, tmp)``.
    Made at import: ``@schema.parametrize()`` needs the schema when the tests are collected (its lazy
    ``from_fixture`` does not work with pytest 9); it takes a fraction of a second."""
    tmp = tempfile.TemporaryDirectory(prefix="fraglab-openapi-")  # removed at exit
    data = Path(tmp.name) / "data"
    app = create_app(Settings(data_dir=data, max_realisations=50, max_tasks=200, export_wait_s=0.0))
    auth = {"Authorization": f"Bearer {read_token(data)}"}
    client = TestClient(app)
    ids = []
    for seed in (1, 2):
        r = client.post(f"{API}/sweeps", json={**BODY, "seed": seed}, headers=auth)
        assert r.status_code == 201, r.text
        ids.append(r.json()["id"])
    assert len(claim_loop(str(data), "openapi-setup", 0.0)) == 8
    for sid in ids:  # their exports and summaries asked for, made by a worker: then served at once
        client.get(f"{API}/sweeps/{sid}/results.h5", headers=auth)
        client.get(f"{API}/sweeps/{sid}/summary", headers=auth)
    assert run_jobs(data) == 4
    return app, auth, ids, tmp


APP, AUTH, IDS, _TMP = _live()
POSITIVE = ["2xx", "3xx", "401", "403", "404", "409", "429", "5xx"]  # schemathesis's default
CONFIG = schemathesis.Config.from_dict(
    {
        # the sweeps with results stand beside generated ids, so export, summary and cancel run on data
        "dictionaries": {"sweeps": {"values": IDS}},
        "parameters": {"path.sweep_id": {"dictionary": "sweeps", "probability": 0.5}},
        "operations": [
            # /health's 503 is its documented "degraded" answer (HealthOut), not a server error: here
            # the queued sweeps of the run have no worker (asserted in the test below)
            {
                "include-operation-id": "service-health",
                "checks": {"not_a_server_error": {"expected-statuses": ["2xx", "3xx", "4xx", "503"]}},
            },
            # a summary no worker has computed yet (a new sweep's: no worker runs here) is the
            # documented 503 with Retry-After
            {
                "include-operation-id": "sweeps-sweep_summary",
                "checks": {"not_a_server_error": {"expected-statuses": ["2xx", "3xx", "4xx", "503"]}},
            },
            # a body within the schema may still break a rule across fields (H <= sample.L, the
            # service's limits per task, total tasks): 422 naming the field, as documented
            {
                "include-operation-id": "sweeps-submit_sweep",
                "checks": {"positive_data_acceptance": {"expected-statuses": POSITIVE + ["422"]}},
            },
        ],
    }
)
schema = schemathesis.openapi.from_asgi(f"{API}/openapi.json", APP, config=CONFIG)


@pytest.fixture(scope="module")
def live():
    return APP, AUTH, IDS


@pytest.mark.timeout(600)
@schema.parametrize()
@settings(
    max_examples=EXAMPLES, derandomize=True, database=None, deadline=None, suppress_health_check=list(HealthCheck)
)
def test_the_live_app_conforms_to_its_schema(case, live):
    _, auth, _ = live
    response = case.call_and_validate(headers=auth)
    if case.path == f"{API}/health" and response.status_code == 503:
        problems = response.json()["problems"]
        assert problems and all(p.startswith("no live worker") for p in problems), problems


def test_the_schema_documents_every_answer(live):
    app, _, _ = live
    doc = TestClient(app).get(f"{API}/openapi.json").json()
    paths = doc["paths"]

    def codes(method, path):
        return set(paths[f"{API}{path}"][method]["responses"])

    assert {"401", "403", "413", "415", "422", "429", "503"} <= codes("post", "/sweeps")
    assert {"401", "404", "503"} <= codes("get", "/sweeps/{sweep_id}")
    assert {"202", "401", "404", "413", "503"} <= codes("get", "/sweeps/{sweep_id}/results.h5")
    assert {"401", "404", "413", "503"} <= codes("get", "/sweeps/{sweep_id}/summary")
    assert {"401", "403", "404", "503"} <= codes("post", "/sweeps/{sweep_id}/cancel")
    assert {"401", "422"} <= codes("get", "/sweeps") and "401" in codes("get", "/workers")
    assert "401" not in codes("get", "/health") and "503" in codes("get", "/health")
    # no 422 where nothing can fail validation (a path string); one error model everywhere
    assert "422" not in codes("get", "/sweeps/{sweep_id}")
    schemas = doc["components"]["schemas"]
    assert "HTTPValidationError" not in schemas and set(schemas["ErrorOut"]["required"]) == {"detail", "message"}
    for path, item in paths.items():
        for method, op in item.items():
            for code, resp in op["responses"].items():
                if code.startswith(("4", "5")) and not (path.endswith("/health") and code == "503"):
                    ref = resp["content"]["application/json"]["schema"]["$ref"]
                    assert ref.endswith("/ErrorOut"), (method, path, code)
    assert paths[f"{API}/sweeps/{{sweep_id}}/results.h5"]["get"]["responses"]["202"]["headers"]["Retry-After"]
    assert paths[f"{API}/sweeps"]["post"]["responses"]["429"]["headers"]["Retry-After"]
    assert paths[f"{API}/sweeps"]["post"]["security"] == [{"bearer": []}]
    grid = schemas["SweepIn"]["properties"]
    assert grid["thicknesses"]["uniqueItems"] is True and grid["velocities"]["uniqueItems"] is True


def test_repeated_grid_values_are_still_refused_with_their_message(live):
    app, auth, _ = live
    r = TestClient(app).post(f"{API}/sweeps", json={**BODY, "thicknesses": [3, 3.0]}, headers=auth)
    assert r.status_code == 422
    assert (
        r.json()["message"]
        == "thicknesses: Value error, value 3.0 is repeated in thicknesses: each value must be given once"
    )


@pytest.mark.parametrize(
    "path, allow",
    [
        ("/sweeps", "GET, POST, OPTIONS"),
        ("/sweeps/x", "GET, DELETE, OPTIONS"),
        ("/sweeps/x/cancel", "POST, OPTIONS"),
        ("/health", "GET, OPTIONS"),
    ],
)
def test_options_and_405_name_every_method_of_the_path(live, path, allow):
    app, _, _ = live
    client = TestClient(app)
    r = client.options(f"{API}{path}")
    assert r.status_code == 204 and r.headers["allow"] == allow and r.content == b""
    r = client.put(f"{API}{path}")
    assert r.status_code == 405 and r.headers["allow"] == allow
    assert r.json()["message"] == f"method PUT is not allowed on {API}{path}: use {allow}"
    assert client.options(f"{API}/no-such-path").status_code == 404


def test_every_schemathesis_check_is_on():
    """The conformance run above uses schemathesis's default set: every check it has, none turned off."""
    from schemathesis.checks import CHECKS, load_all_checks

    load_all_checks()
    assert set(ALL_CHECKS) <= set(CHECKS.get_all_names())
    for result in schema.get_all_operations():
        config = schema.config.checks_config_for(operation=result.ok(), phase=None)
        for name in CHECKS.get_all_names():
            assert config.get_by_name(name=name).enabled, name
