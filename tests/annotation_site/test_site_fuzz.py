"""A short schemathesis run against the JSON API's OpenAPI spec on a live server: no 5xx, only documented status
codes, responses matching their schemas."""
from __future__ import annotations

import httpx
import schemathesis
from hypothesis import HealthCheck, given, settings
from schemathesis.checks import (content_type_conformance, not_a_server_error, response_schema_conformance,
                                 status_code_conformance)

CHECKS = [not_a_server_error, status_code_conformance, content_type_conformance, response_schema_conformance]


def test_openapi_fuzz(live):
    srv, url, admin_token = live
    spec = httpx.get(srv.url + "/openapi.json").json()
    assert {"/api/v1/sessions", "/api/v1/tasks/claim", "/api/v1/tasks/{task_id}/submit"} <= set(spec["paths"])
    r = httpx.post(srv.url + "/api/v1/sessions", json={"study": "s1", "platform": "api", "worker_id": "fuzzer"})
    worker = {"Authorization": "Bearer " + r.json()["token"]}
    admin = {"Authorization": "Bearer " + admin_token}
    schema = schemathesis.openapi.from_dict(spec)
    ran, calls = 0, []
    for result in schema.get_all_operations():
        op = result.ok()
        headers = admin if op.path.startswith("/api/v1/admin") else worker

        @given(case=op.as_strategy())
        @settings(max_examples=12, deadline=None, database=None,
                  suppress_health_check=list(HealthCheck), derandomize=True)
        def run(case):
            response = case.call(base_url=srv.url, headers=headers, timeout=20)
            calls.append(response.status_code)
            case.validate_response(response, checks=CHECKS)

        run()
        ran += 1
    assert ran >= 9 and len(calls) >= 5 * ran, (ran, len(calls))
    print(sorted(set(calls)))
    assert httpx.get(srv.url + "/healthz").status_code == 200  # still serving
