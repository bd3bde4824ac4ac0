"""The dashboard over HTTP: the plot and throughput routes under /api/v1/reports/{id} and the
admin pages /admin and /admin/iterations/{id}, over the rows of tests/server/dashboard_rows.py."""

from __future__ import annotations

from server.db.models import Iteration, Policy, TrainingMetric
from server.services import plots
from tests.server.dashboard_rows import PNG_SIGNATURE, png_size

# ---- routes ------------------------------------------------------------------------------------

PLOTS = ("learning_curves.png", "consistency.png", "tsne/HandOver.png")


def test_plot_routes_are_for_admins(client, make_user, built):
    labeler = make_user("labeler")
    for name in PLOTS:
        url = f"/api/v1/reports/{built.iteration_id}/plots/{name}"
        assert client.get(url).status_code == 401, name
        assert client.get(url, headers=labeler.headers).status_code == 403, name
    assert client.get(f"/api/v1/reports/{built.iteration_id}/throughput").status_code == 401


def test_plot_routes_404_for_an_unknown_iteration(client, admin):
    for url in [f"/api/v1/reports/999/plots/{name}" for name in PLOTS] + ["/api/v1/reports/999/throughput"]:
        response = client.get(url, headers=admin.headers)
        assert response.status_code == 404, url
        assert "iteration 999 does not exist" in response.json()["detail"]


def test_plots_are_pngs_with_an_etag(client, admin, built):
    for name in PLOTS:
        url = f"/api/v1/reports/{built.iteration_id}/plots/{name}"
        response = client.get(url, headers=admin.headers)
        assert response.status_code == 200, (name, response.text)
        assert response.headers["content-type"] == "image/png"
        assert response.content.startswith(PNG_SIGNATURE) and len(response.content) > 1_000
        assert "no-cache" in response.headers["cache-control"]
        again = client.get(url, headers=admin.headers | {"If-None-Match": response.headers["etag"]})
        assert again.status_code == 304 and again.content == b"", name
    curves = client.get(
        f"/api/v1/reports/{built.iteration_id}/plots/learning_curves.png", headers=admin.headers
    )
    assert png_size(curves.content)[0] > 700  # two task columns


def test_the_learning_curves_etag_changes_with_a_new_metrics_row(client, admin, db, built):
    url = f"/api/v1/reports/{built.iteration_id}/plots/learning_curves.png"
    etag = client.get(url, headers=admin.headers).headers["etag"]
    with db.session() as session:
        session.add(
            TrainingMetric(policy_id=built.finetuned[0], step=4, values={"task_reward": 0.9, "r_hf": 0.5})
        )
        session.commit()
    response = client.get(url, headers=admin.headers | {"If-None-Match": etag})
    assert response.status_code == 200 and response.headers["etag"] != etag


def test_plots_without_data_are_404_with_the_reason(client, admin, db, store):
    with db.session() as session:
        iteration = Iteration(
            index=1, status="running", phase="training_policies", config={"tasks": ["HandOver"]}
        )
        session.add(iteration)
        session.flush()
        session.add(Policy(iteration_id=iteration.id, task="HandOver", seed=0))
        session.commit()
        iteration_id = iteration.id
    base = f"/api/v1/reports/{iteration_id}/plots"
    response = client.get(f"{base}/learning_curves.png", headers=admin.headers)
    assert response.status_code == 404 and "no training metrics yet" in response.json()["detail"]
    response = client.get(f"{base}/consistency.png", headers=admin.headers)
    assert response.status_code == 404 and "not been analysed" in response.json()["detail"]
    response = client.get(f"{base}/tsne/HandOver.png", headers=admin.headers)
    assert response.status_code == 404 and "no t-SNE plot of HandOver" in response.json()["detail"]


def test_a_tsne_path_whose_file_is_gone_is_404(client, admin, built, store):
    store.path(f"reports/iteration-{built.iteration_id}/tsne-HandOver.png").unlink()
    response = client.get(
        f"/api/v1/reports/{built.iteration_id}/plots/tsne/HandOver.png", headers=admin.headers
    )
    assert response.status_code == 404
    response = client.get(
        f"/api/v1/reports/{built.iteration_id}/plots/tsne/DoorOpen.png", headers=admin.headers
    )
    assert response.status_code == 404  # its row has no path


def test_throughput_route(client, admin, built):
    body = client.get(f"/api/v1/reports/{built.iteration_id}/throughput", headers=admin.headers).json()
    assert (body["labels"], body["last_hour"]) == (10, 10)
    assert sorted(row["labels"] for row in body["labelers"]) == [5, 5]


# ---- pages -------------------------------------------------------------------------------------


def _login(client, account) -> None:
    response = client.post("/login", data={"username": account.username, "password": account.password})
    assert response.status_code in (200, 303), response.text


def test_the_iteration_page_is_gated_like_admin(client, make_user, built):
    url = f"/admin/iterations/{built.iteration_id}"
    response = client.get(url, follow_redirects=False)
    assert response.status_code == 303 and response.headers["location"] == f"/login?next={url}"
    _login(client, make_user("labeler"))
    assert client.get(url).status_code == 403
    client.post("/logout")
    _login(client, make_user("admin"))
    missing = client.get("/admin/iterations/999")
    assert missing.status_code == 404 and "iteration 999 does not exist" in missing.text


def test_the_iteration_page_renders_the_report(client, make_user, built):
    _login(client, make_user("admin"))
    page = client.get(f"/admin/iterations/{built.iteration_id}")
    assert page.status_code == 200
    text = page.text
    main = text.split("<main")[1].split("</main>")[0]
    assert "http://" not in main and "https://" not in main  # nothing from a CDN
    assert "/static/js/admin_iteration.js" in text
    assert text.count("<progress") == 5 + 2  # the phases, train and eval labels
    assert 'aria-label="labeling: 2 of 4"' in text
    assert f"/api/v1/reports/{built.iteration_id}/plots/learning_curves.png?v=" in text
    assert f"/api/v1/reports/{built.iteration_id}/plots/consistency.png?v=" in text
    assert f"/api/v1/reports/{built.iteration_id}/plots/tsne/HandOver.png?v=" in text
    assert "/plots/tsne/DoorOpen.png" not in text
    assert "75.0 %" in text  # RM validation accuracy and HandOver's Policy+RM share
    assert "80.0 ± 10.0 %" in text  # HandOver fine-tuned success
    assert client.get("/static/js/admin_iteration.js").status_code == 200


def test_an_iteration_without_data_renders_honest_placeholders(client, make_user, db):
    with db.session() as session:
        iteration = Iteration(index=1, status="created", config={"tasks": ["HandOver"], "pairs_per_batch": 3})
        session.add(iteration)
        session.commit()
        iteration_id = iteration.id
    _login(client, make_user("admin"))
    text = client.get(f"/admin/iterations/{iteration_id}").text
    assert "No training metrics yet" in text and "Not analysed yet" in text
    assert "No reward model yet" in text and "no eval batch yet" in text
    assert "<img" not in text


def test_the_list_links_iterations_and_shows_labels_and_accuracy(client, make_user, built):
    _login(client, make_user("admin"))
    text = client.get("/admin").text
    assert f'href="/admin/iterations/{built.iteration_id}"' in text
    assert f'href="/admin/iterations/{built.parent_id}"' in text
    assert "2 / 4" in text and "8 / 8" in text  # train and eval labels of iteration 2
    assert "75.0 %" in text  # iteration 1's RM


def test_a_second_client_gets_the_png_without_a_second_rendering(client, admin, built, monkeypatch):
    calls = []
    real = plots.learning_curves_png
    monkeypatch.setattr(plots, "learning_curves_png", lambda *a, **kw: calls.append(1) or real(*a, **kw))
    url = f"/api/v1/reports/{built.iteration_id}/plots/learning_curves.png"
    first, second = (client.get(url, headers=admin.headers) for _ in range(2))
    assert first.status_code == second.status_code == 200
    assert first.content == second.content and len(calls) == 1


def test_the_iteration_page_says_how_the_train_pairs_are_chosen(client, make_user, db):
    config = {"tasks": ["HandOver"], "pairs_per_batch": 3}
    with db.session() as session:
        first = Iteration(index=1, status="done", config=config | {"pair_selection": "disagreement"})
        session.add(first)
        session.flush()
        second = Iteration(
            index=2, parent_id=first.id, status="created",
            config=config | {"pair_selection": "disagreement", "uniform_share": 0.3},
        )  # fmt: skip
        uniform = Iteration(index=3, status="created", config=config)
        session.add_all([second, uniform])
        session.commit()
        ids = first.id, second.id, uniform.id
    _login(client, make_user("admin"))

    def shown(iteration_id: int) -> str:
        text = client.get(f"/admin/iterations/{iteration_id}").text
        cell = text.split('data-field="pair_selection">')[1].split("</dd>")[0]
        return " ".join(cell.replace('<span class="muted">', "").replace("</span>", "").split())

    assert shown(ids[0]) == "uniform (disagreement asked for; it needs the parent's reward model)"
    assert shown(ids[1]) == (
        f"disagreement by iteration {ids[0]}'s reward model, 30 % of each task's pairs drawn uniformly"
    )
    assert shown(ids[2]) == "uniform"
