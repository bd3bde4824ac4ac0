"""The iteration API on a scored pair selection with no parent RM: the warm-up batch it needs
(its uniform share) and the RM that chooses after it, refused up front when they cannot work."""

from __future__ import annotations

from tests.server.test_iterations import BODY


def test_a_first_iteration_refuses_a_warm_up_of_no_pair_and_disagreement_without_an_ensemble(client, admin):
    def create(**fields):
        return client.post("/api/v1/iterations", headers=admin.headers, json=BODY | fields)

    tiny = create(pair_selection="entropy", uniform_share=0.1)  # round(0.1 * 3) = 0 pairs
    assert tiny.status_code == 422, tiny.text
    assert tiny.json()["detail"].startswith("uniform_share: 0.1 of 3 pairs is no pair")
    single = create(pair_selection="disagreement", uniform_share=0.34)
    assert single.status_code == 422, single.text
    assert single.json()["detail"].startswith("rm.ensemble_size: disagreement after the warm-up batch")
    assert client.get("/api/v1/iterations", headers=admin.headers).json()["count"] == 0

    accepted = [
        create(pair_selection="entropy", uniform_share=0.34),  # one member scores entropy
        create(pair_selection="disagreement", uniform_share=0.34, rm={"ensemble_size": 2}),
        create(pair_selection="disagreement", uniform_share=1.0),  # all uniform: no RM chooses
        create(pair_selection="uniform", uniform_share=0.0),  # the share is unused
    ]
    assert [response.status_code for response in accepted] == [202] * 4, [r.text for r in accepted]
    detail = client.get(f"/api/v1/iterations/{accepted[1].json()['id']}", headers=admin.headers).json()
    assert (detail["config"]["pair_selection"], detail["config"]["uniform_share"]) == ("disagreement", 0.34)
    labeling = next(phase for phase in detail["progress"] if phase["phase"] == "labeling")
    assert (labeling["current"], labeling["total"]) == (0, 3)  # the plan: pairs_per_batch x labels_per_pair
