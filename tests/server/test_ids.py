"""Ids outside 1 .. 2^31 - 1 get 422 naming the field on every route that takes one, never a 500."""

from __future__ import annotations

import re

import pytest

from server.schemas.ids import MAX_ID
from server.security import create_access_token
from tests.conftest import TEST_SECRET

BAD_IDS = (2**31, 2**63, 10**30, 0, -1)  # 2**31: one past PostgreSQL's INTEGER, a 500 there before


def _id_routes() -> list[tuple[str, str, list[str]]]:
    """(method, path template, id parameter names) of every route with an ``*_id`` path parameter."""
    from server.app import ROUTERS

    found = []
    for route in (r for router in ROUTERS for r in router.routes):
        names = re.findall(r"{(\w+_id)}", getattr(route, "path", ""))
        if names:
            found += [(method, route.path, names) for method in sorted(route.methods - {"HEAD"})]
    return found


@pytest.mark.db
def test_every_route_refuses_an_id_out_of_range_with_422_naming_it(client, admin, make_user):
    labeler = make_user("labeler")
    routes = _id_routes()
    assert len(routes) >= 15, routes  # the walk finds the routes, so a new one is covered too
    for method, template, names in routes:
        for bad in BAD_IDS:
            path = template
            for name in names:
                path = path.replace("{" + name + "}", str(bad))
            path = re.sub(r"{\w+}", "HandOver", path)  # other path parameters (a task name)
            answers = [client.request(method, path, headers=who.headers) for who in (admin, labeler)]
            # The role the route is for gets 422 naming the id; the other may be refused first (403).
            assert all(a.status_code in (403, 422) for a in answers), (method, path, answers)
            refused = [a for a in answers if a.status_code == 422]
            assert refused and all(names[0] in a.text for a in refused), (method, path, answers[0].text)


@pytest.mark.db
def test_labeler_inputs_with_huge_ids_get_422_and_store_nothing(client, make_user):
    labeler = make_user("labeler")
    huge = str(MAX_ID + 1)
    response = client.get(f"/api/v1/pairs/next?exclude={huge}", headers=labeler.headers)
    assert response.status_code == 422 and "exclude" in response.text, response.text
    body = {"pair_id": MAX_ID + 1, "choice": "left", "client_token": "token-123456"}
    response = client.post("/api/v1/labels", json=body, headers=labeler.headers)
    assert response.status_code == 422 and "pair_id" in response.text, response.text
    assert client.get("/api/v1/labels/summary", headers=labeler.headers).json()["total"] == 0


@pytest.mark.db
def test_batch_bodies_with_ids_out_of_range_get_422(client, admin):
    cases = {
        "pairs": {"purpose": "train", "pairs": [[1, MAX_ID + 1]]},
        "iteration_id": {"purpose": "train", "pairs": [[1, 2]], "iteration_id": 10**30},
        "gold_preferred": {"purpose": "gold", "pairs": [[1, 2]], "gold_preferred": [0]},
    }
    for field, body in cases.items():
        response = client.post("/api/v1/batches", json=body, headers=admin.headers)
        assert response.status_code == 422, (field, response.text)
        assert field in response.text, response.text
    response = client.get(f"/api/v1/exports/preferences?batch={MAX_ID + 1}", headers=admin.headers)
    assert response.status_code == 422 and "batch" in response.text


@pytest.mark.db
def test_a_signed_token_whose_subject_is_no_storable_id_is_401(client):
    for subject in (10**30, 0):
        token, _ = create_access_token(subject, TEST_SECRET, 5)
        response = client.get("/api/v1/users/me", headers={"Authorization": f"Bearer {token}"})
        assert response.status_code == 401, response.text
