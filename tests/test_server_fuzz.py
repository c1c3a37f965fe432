"""A bounded schemathesis run over the served OpenAPI document: no 5xx, every answer documented
and shaped as documented. Called as a technician (cookie) and as a robot (token), so the fuzz gets
past authentication into the handlers."""
from __future__ import annotations

import atexit
import shutil
import tempfile
from pathlib import Path

import schemathesis
from hypothesis import HealthCheck, settings
from schemathesis.checks import (
    content_type_conformance,
    not_a_server_error,
    response_schema_conformance,
    status_code_conformance,
)

from app.server import create_app
from app.server.auth import SESSION_COOKIE
from storage.accounts import Accounts
from tests.server_support import jpeg

_DATA = Path(tempfile.mkdtemp(prefix="doorqual-fuzz-")) / "data"
atexit.register(shutil.rmtree, _DATA.parent, True)  # schemathesis needs the app at import time
APP = create_app(_DATA)
_store = APP.state.store
_store.create_environment("floor-1")
_store.add_capture(_store.environment("floor-1").id, jpeg(1), robot="giraff-x")
_accounts = Accounts(_store)
_user = _accounts.add_user("ana", "correct horse")
COOKIE = _accounts.create_session(_user)
_, TOKEN = _accounts.create_token("giraff-x", ["floor-1"])

schema = schemathesis.openapi.from_asgi("/api/v1/openapi.json", APP)
CHECKS = [not_a_server_error, status_code_conformance, content_type_conformance, response_schema_conformance]
FUZZ = settings(max_examples=40, deadline=None, database=None,
                suppress_health_check=list(HealthCheck))


@schema.parametrize()
@FUZZ
def test_fuzz_as_technician(case):
    # Logging out would end the session the rest of the run uses.
    if case.path == "/api/v1/logout":
        return
    case.call_and_validate(headers={"Cookie": f"{SESSION_COOKIE}={COOKIE}"}, checks=CHECKS)


@schema.parametrize()
@FUZZ
def test_fuzz_as_robot(case):
    case.call_and_validate(headers={"Authorization": f"Bearer {TOKEN}"}, checks=CHECKS)
