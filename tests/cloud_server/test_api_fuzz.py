"""The API against its own OpenAPI schema (schemathesis, a bounded number of examples per operation): no
input a robot or an operator can send makes the server fail. Every generated request, valid or not, is
answered without a 5xx: input errors are 4xx with the API's error shape."""

from __future__ import annotations

import base64
import json

import pytest
import schemathesis
from hypothesis import HealthCheck, settings
from schemathesis.checks import not_a_server_error

from cloud_server.robots.services import robot_create

MAX_EXAMPLES = 8  # per operation and caller: every operation, within the suite's time


def _load_schema():
    """The API's own OpenAPI document (drf-spectacular, no request, no database), served in-process."""
    from drf_spectacular.generators import SchemaGenerator  # noqa: PLC0415

    from cloud_server.wsgi import application  # noqa: PLC0415

    raw = json.loads(json.dumps(SchemaGenerator().get_schema(request=None, public=True), default=str))
    loaded = schemathesis.openapi.from_dict(raw)
    loaded.app = application
    return loaded


schema = _load_schema()


@pytest.fixture
def callers(db, django_user_model, settings, tmp_path):
    settings.MEDIA_ROOT = tmp_path / "media"
    settings.FIL_THROTTLE_RATES = {}  # the fuzzer is not to be rate-limited out of its examples
    _, token = robot_create(name="fuzz-robot", sensor="rgb")
    django_user_model.objects.create_user("fuzz-op", password="pw-fuzz", is_staff=True)
    staff = base64.b64encode(b"fuzz-op:pw-fuzz").decode()
    return {"robot": {"Authorization": f"Bearer {token}"}, "staff": {"Authorization": f"Basic {staff}"}}


def _check(case, headers) -> None:
    if case.path == "/api/v1/health/":  # 503 is its answer while no worker runs (none does here)
        response = case.call(headers=headers)
        assert response.status_code in (200, 503) or 400 <= response.status_code < 500, response.text
        return
    response = case.call_and_validate(headers=headers, checks=[not_a_server_error])
    if response.status_code >= 400 and response.headers.get("Content-Type", "").startswith("application/json"):
        body = response.json()
        assert "error" in body and body["error"]["status"] == response.status_code, body


FUZZ = settings(max_examples=MAX_EXAMPLES, deadline=None, suppress_health_check=list(HealthCheck), database=None)


@schema.parametrize()
@FUZZ
def test_no_request_of_a_robot_makes_the_server_fail(case, callers):
    _check(case, callers["robot"])


@schema.parametrize()
@FUZZ
def test_no_request_of_an_operator_makes_the_server_fail(case, callers):
    _check(case, callers["staff"])
