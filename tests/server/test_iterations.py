"""The iteration API: validation, launch, progress, cancel and advance (no worker)."""

from __future__ import annotations

import dataclasses
import json
import uuid

from server.db.models import Iteration
from server.schemas.iterations import FINETUNE_FIELDS, PPO_FIELDS, PPO_PRESETS, RM_FIELDS

BODY = {"tasks": ["HandOver"], "seeds_per_task": 2, "ppo": {"total_iterations": 4}, "pairs_per_batch": 3}


def test_config_field_names_match_the_worker_dataclasses():
    from worker.training.finetune import FinetuneRewardConfig
    from worker.training.ppo.config import PPOConfig
    from worker.training.rm.trainer import RMTrainConfig

    def names(cls):
        return {f.name for f in dataclasses.fields(cls)}

    assert names(PPOConfig) - {"task", "seed"} == PPO_FIELDS
    assert names(RMTrainConfig) | {"ensemble_size"} == RM_FIELDS
    assert names(FinetuneRewardConfig) == FINETUNE_FIELDS


def test_every_worker_default_passes_the_typed_overrides():
    from server.schemas.training_configs import (
        FinetuneOverrides,
        PPOOverrides,
        RMOverrides,
        checked_overrides,
    )
    from worker.training.finetune import FinetuneRewardConfig
    from worker.training.ppo.config import PRESETS, PPOConfig, config_for_task
    from worker.training.rm.trainer import RMTrainConfig

    ppo = PPOConfig().to_dict()
    del ppo["task"], ppo["seed"]
    assert checked_overrides("ppo", PPOOverrides, ppo) == ppo
    for preset in PRESETS:
        cpu = config_for_task("HandOver", preset).to_dict()
        del cpu["task"], cpu["seed"]
        checked_overrides("ppo", PPOOverrides, cpu | {"preset": preset, "env_steps": 1000})
    checked_overrides("finetune", FinetuneOverrides, dataclasses.asdict(FinetuneRewardConfig()))
    checked_overrides("rm", RMOverrides, dataclasses.asdict(RMTrainConfig()) | {"ensemble_size": 3})


def test_every_worker_default_fits_the_default_setting_bounds():
    from server.config import Settings
    from server.schemas.training_configs import PPOOverrides, RMOverrides, setting_bound_problem
    from worker.training.ppo.config import PRESETS, config_for_task
    from worker.training.rm.trainer import RMTrainConfig

    defaults = Settings(secret_key="x" * 40)
    for preset in PRESETS:
        ppo = config_for_task("HandOver", preset).to_dict()
        assert setting_bound_problem("ppo", PPOOverrides, ppo, defaults) is None, preset
    rm = dataclasses.asdict(RMTrainConfig()) | {"ensemble_size": 3}
    assert setting_bound_problem("rm", RMOverrides, rm, defaults) is None


def test_bounds_come_from_settings_that_an_admin_can_raise(client, admin, settings, monkeypatch):
    from fastapi.testclient import TestClient

    from server.app import create_app
    from server.config import Settings
    from server.schemas.training_configs import SETTING_BOUNDS

    over = {
        "ppo.num_envs": (BODY | {"ppo": {"num_envs": 65_537}}, "DEXPREFS_MAX_NUM_ENVS"),
        "finetune_ppo.env_steps": (
            BODY | {"finetune_ppo": {"env_steps": 10**10 + 1}},
            "DEXPREFS_MAX_ENV_STEPS",
        ),
        "ppo.total_iterations": (
            BODY | {"ppo": {"total_iterations": 10_000_001}},
            "DEXPREFS_MAX_TOTAL_ITERATIONS",
        ),
        "rm.ensemble_size": (BODY | {"rm": {"ensemble_size": 33}}, "DEXPREFS_MAX_RM_ENSEMBLE_SIZE"),
        "rm.max_steps": (BODY | {"rm": {"max_steps": 100_000_001}}, "DEXPREFS_MAX_RM_STEPS"),
    }
    for field, (body, setting) in over.items():
        response = client.post("/api/v1/iterations", headers=admin.headers, json=body)
        assert response.status_code == 422, response.text
        assert response.json()["detail"].startswith(f"{field}: Input should be less than or equal to")
        assert setting in response.json()["detail"]
    assert client.get("/api/v1/iterations", headers=admin.headers).json()["count"] == 0

    for name, value in {
        "DEXPREFS_MAX_NUM_ENVS": "131072",
        "DEXPREFS_MAX_ENV_STEPS": str(10**11),
        "DEXPREFS_MAX_TOTAL_ITERATIONS": "20000000",
        "DEXPREFS_MAX_RM_ENSEMBLE_SIZE": "64",
        "DEXPREFS_MAX_RM_STEPS": str(10**9),
    }.items():
        monkeypatch.setenv(name, value)
    # The test's own settings, less the bounds, which now come from the environment.
    bounds = {setting for fields in SETTING_BOUNDS.values() for setting in fields.values()}
    raised = Settings(**settings.model_dump(exclude=bounds))
    assert (raised.max_num_envs, raised.max_rm_ensemble_size) == (131_072, 64)
    application = create_app(raised)
    with TestClient(application) as raised_client:
        for field, (body, _setting) in over.items():
            response = raised_client.post("/api/v1/iterations", headers=admin.headers, json=body)
            assert response.status_code == 202, (field, response.text)
        listed = raised_client.get("/api/v1/iterations", headers=admin.headers).json()
    application.state.db.dispose()
    assert listed["count"] == len(over)
    assert any(iteration["config"]["ppo"] == {"num_envs": 65_537} for iteration in listed["data"])


def test_task_names_match_the_registry():
    import sim
    from server.schemas.iterations import TASK_NAMES

    assert list(TASK_NAMES) == sim.list_tasks()


def test_preset_names_match_the_worker():
    from worker.training.ppo.config import PRESETS

    assert set(PPO_PRESETS) == set(PRESETS)


def test_bad_bodies_get_422_with_the_reason(client, admin):
    cases = {
        "unknown field(s) num_env": BODY | {"ppo": {"num_env": 8}},
        "greater than or equal to 2": BODY | {"seeds_per_task": 1},
        "each task at most once": BODY | {"tasks": ["HandOver", "HandOver"]},
        "Extra inputs are not permitted": BODY | {"rollouts": 3},
        "rm: unknown field(s) steps": BODY | {"rm": {"steps": 3}},
        "ppo.preset: Input should be 'paper' or 'cpu'": BODY | {"ppo": {"preset": "gpu"}},
        "tasks: unknown task(s) 'NoSuchTask'": BODY | {"tasks": ["NoSuchTask"]},
        "ppo.total_iterations: Input should be a valid integer": BODY | {"ppo": {"total_iterations": 1e15}},
        "ppo.num_envs: Input should be less than or equal to 65536": BODY | {"ppo": {"num_envs": 10**9}},
        "ppo.total_iterations: Input should be greater than or equal to 1": BODY
        | {"ppo": {"total_iterations": -5}},
        "ppo.learning_rate: Input should be a valid number": BODY | {"ppo": {"learning_rate": "abc"}},
        "ppo.normalize_obs: Input should be a valid boolean": BODY | {"ppo": {"normalize_obs": 1}},
        "ppo.actor_hidden.0: Input should be greater than or equal to 1": BODY
        | {"ppo": {"actor_hidden": [0]}},
        "finetune.variant: Input should be 'task', 'rm', 'kl_ablation' or 'reward_engineering'": BODY
        | {"finetune": {"variant": "magic"}},
        "rm.val_fraction: Input should be less than or equal to 0.9": BODY | {"rm": {"val_fraction": 2}},
        "from_scratch": BODY | {"from_scratch": 0},
        "tasks: unknown task(s) ''": BODY | {"tasks": [""]},
        "tasks: unknown task(s) 'xxxxxxxx": BODY | {"tasks": ["x" * 10_000]},
        "ppo.env_steps: Input should be greater than or equal to 1": BODY | {"ppo": {"env_steps": 0}},
        "ppo.env_steps: Input should be a valid integer": BODY | {"ppo": {"env_steps": "many"}},
        "finetune_ppo: give env_steps or total_iterations, not both": BODY
        | {"finetune_ppo": {"env_steps": 512, "total_iterations": 2}},
    }
    for needle, body in cases.items():
        response = client.post("/api/v1/iterations", headers=admin.headers, json=body)
        assert response.status_code == 422, body
        assert needle in response.text, response.text
    raw = '{"tasks": ["HandOver"], "ppo": {"gamma": NaN}}'  # what a careless client's json.dumps sends
    response = client.post(
        "/api/v1/iterations", headers={**admin.headers, "Content-Type": "application/json"}, content=raw
    )
    assert response.status_code == 422 and "ppo.gamma: Input should be a finite number" in response.text
    assert client.get("/api/v1/iterations", headers=admin.headers).json()["count"] == 0


def test_only_admins_launch_or_read(client, make_user):
    labeler = make_user("labeler")
    assert client.post("/api/v1/iterations", headers=labeler.headers, json=BODY).status_code == 403
    assert client.get("/api/v1/iterations", headers=labeler.headers).status_code == 403
    assert client.get("/api/v1/iterations").status_code == 401


def test_launch_read_and_cancel(client, admin):
    response = client.post("/api/v1/iterations", headers=admin.headers, json=BODY)
    assert response.status_code == 202, response.text
    iteration_id = response.json()["id"]
    listed = client.get("/api/v1/iterations", headers=admin.headers).json()
    assert listed["count"] == 1 and listed["data"][0]["id"] == iteration_id
    detail = client.get(f"/api/v1/iterations/{iteration_id}", headers=admin.headers).json()
    assert detail["status"] == "created" and detail["index"] == 1 and detail["jobs"] == []
    totals = {p["phase"]: (p["current"], p["total"]) for p in detail["progress"]}
    assert totals == {
        "training_policies": (0, 2), "collecting": (0, 2), "rendering": (0, 10), "labeling": (0, 3),
        "training_rm": (0, 1),
    }  # fmt: skip
    assert client.get("/api/v1/iterations/999", headers=admin.headers).status_code == 404

    advance = client.post(f"/api/v1/iterations/{iteration_id}/advance", headers=admin.headers)
    assert advance.status_code == 409 and "only labeling" in advance.json()["detail"]
    cancelled = client.post(f"/api/v1/iterations/{iteration_id}/cancel", headers=admin.headers)
    assert cancelled.status_code == 200 and cancelled.json()["status"] == "cancelled"
    again = client.post(f"/api/v1/iterations/{iteration_id}/cancel", headers=admin.headers)
    assert again.status_code == 409
    assert again.json()["detail"] == f"iteration {iteration_id} is already cancelled"


def test_the_status_enums_are_what_the_rest_schema_and_the_rows_say():
    """``IterationPublic.status`` lists the values of ``IterationStatus``; both enums are ``str``
    enums, so a status formats, compares and serialises as its plain value."""
    import typing

    from server.db.models import IterationStatus, RewardModelStatus
    from server.schemas.iterations import Status

    assert list(typing.get_args(Status)) == [member.value for member in IterationStatus]
    for member in [*IterationStatus, *RewardModelStatus]:
        assert member == member.value and f"{member}" == member.value
        assert json.dumps({"status": member}) == json.dumps({"status": member.value})


def test_a_committed_iteration_whose_message_cannot_be_sent_is_202_once(client, admin, app, tmp_path, caplog):
    # A result backend in a folder that does not exist: sending raises after the commit.
    app.state.settings.result_backend = f"db+sqlite:///{tmp_path}/missing/dir/results.sqlite"
    app.state.settings.broker_url = f"sqla+sqlite:///{tmp_path}/missing/dir/broker.sqlite"
    response = client.post("/api/v1/iterations", headers=admin.headers, json=BODY)
    assert response.status_code == 202, response.text
    listed = client.get("/api/v1/iterations", headers=admin.headers).json()
    assert [i["id"] for i in listed["data"]] == [response.json()["id"]]
    assert listed["data"][0]["status"] == "created"  # the worker's tick advances it once it can
    assert any("could not send iteration.advance" in r.getMessage() for r in caplog.records)


def test_a_later_iteration_needs_a_done_parent_with_the_tasks(client, admin, db):
    first = client.post("/api/v1/iterations", headers=admin.headers, json=BODY).json()["id"]
    response = client.post("/api/v1/iterations", headers=admin.headers, json=BODY | {"parent_id": first})
    assert response.status_code == 422 and "not done" in response.json()["detail"]
    with db.session() as session:
        session.get(Iteration, first).status = "done"
        session.commit()
    other = BODY | {"tasks": ["CatchUnderarm"]}
    response = client.post("/api/v1/iterations", headers=admin.headers, json=other)
    assert response.status_code == 422 and "from_scratch" in response.json()["detail"]
    second = client.post("/api/v1/iterations", headers=admin.headers, json=BODY).json()["id"]
    detail = client.get(f"/api/v1/iterations/{second}", headers=admin.headers).json()
    assert detail["parent_id"] == first and detail["index"] == 2
    fresh = client.post("/api/v1/iterations", headers=admin.headers, json=other | {"from_scratch": True})
    assert fresh.status_code == 202
    assert (
        client.get(f"/api/v1/iterations/{fresh.json()['id']}", headers=admin.headers).json()["parent_id"]
        is None
    )


def test_advance_ends_labeling_once_a_label_is_in(client, admin, db, upload, make_user):
    iteration_id = client.post("/api/v1/iterations", headers=admin.headers, json=BODY).json()["id"]
    with db.session() as session:
        row = session.get(Iteration, iteration_id)
        row.status, row.phase = "running", "labeling"
        session.commit()
    ids = [upload(seed=i) for i in range(3)]
    body = {"purpose": "train", "pairs": [ids[:2], ids[1:]], "iteration_id": iteration_id}
    assert client.post("/api/v1/batches", headers=admin.headers, json=body).status_code == 201
    url = f"/api/v1/iterations/{iteration_id}/advance"
    response = client.post(url, headers=admin.headers)
    assert response.status_code == 409 and "no labels yet" in response.json()["detail"]

    labeler = make_user("labeler")
    pair = client.get("/api/v1/pairs/next", headers=labeler.headers).json()
    label = {"pair_id": pair["pair_id"], "choice": "left", "client_token": uuid.uuid4().hex}
    assert client.post("/api/v1/labels", headers=labeler.headers, json=label).status_code == 201
    detail = client.get(f"/api/v1/iterations/{iteration_id}", headers=admin.headers).json()
    labeling = next(p for p in detail["progress"] if p["phase"] == "labeling")
    assert (labeling["current"], labeling["total"], labeling["state"]) == (1, 2, "active")
    response = client.post(url, headers=admin.headers)
    assert response.status_code == 202 and response.json()["phase"] == "training_rm"


def test_the_admin_page_shows_iterations_with_progress_bars(client, make_user):
    admin = make_user("admin", password="password-123")
    labeler = make_user("labeler", password="password-123")
    client.post("/api/v1/iterations", headers=admin.headers, json=BODY)
    page = client.get("/admin", follow_redirects=False)
    assert page.status_code == 303 and page.headers["location"] == "/login?next=/admin"

    client.post("/login", data={"username": labeler.username, "password": "password-123"})
    assert client.get("/admin").status_code == 403
    client.post("/logout")
    client.post("/login", data={"username": admin.username, "password": "password-123"})
    page = client.get("/admin")
    assert page.status_code == 200
    assert page.text.count("<progress") == 5 and 'data-iteration="1"' in page.text
    assert (
        "/static/js/admin.js" in page.text and "http" not in page.text.split("<main")[1].split("</main>")[0]
    )
    assert client.get("/static/js/admin.js").status_code == 200
    assert client.get("/api/v1/iterations").json()["count"] == 1  # the page's cookie works for its refresh


def test_the_competent_originals_config_is_a_valid_iteration():
    from pathlib import Path

    from server.schemas.iterations import IterationCreate
    from worker.training.ppo.config import config_for_task

    path = Path(__file__).resolve().parents[2] / "docs" / "results" / "competent.json"
    body = IterationCreate.model_validate(json.loads(path.read_text()))
    ppo = config_for_task(body.tasks[0], **body.ppo, seed=0)
    assert (ppo.variant, ppo.adaptive_lr, body.seeds_per_task) == ("diversity", False, 3)
    assert (ppo.final_noise_std, ppo.success_bonus, ppo.keep_success_threshold) == (0.1, 1.0, 0.8)
    assert (
        ppo.total_iterations * ppo.batch_size
        >= body.ppo["env_steps"]
        > (ppo.total_iterations - 1) * ppo.batch_size
    )
    assert ppo.keep_success_threshold == 0.8 and ppo.anneal_lr and ppo.final_noise_std == 0.1


def test_rm_labeler_model_is_accepted_and_an_unknown_one_refused(client, admin):
    from server.schemas.training_configs import LABELER_MODEL_NAMES
    from worker.training.rm.labelers import LABELER_MODELS

    assert LABELER_MODEL_NAMES == LABELER_MODELS
    body = BODY | {"rm": {"labeler_model": "mistake", "labeler_lr": 0.1}}
    accepted = client.post("/api/v1/iterations", headers=admin.headers, json=body)
    assert accepted.status_code == 202, accepted.text
    detail = client.get(f"/api/v1/iterations/{accepted.json()['id']}", headers=admin.headers).json()
    assert detail["config"]["rm"] == {"labeler_model": "mistake", "labeler_lr": 0.1}

    for rm, needle in {
        "oracle": "rm.labeler_model: Input should be 'none', 'mistake' or 'temperature'",
        1: "rm.labeler_model: Input should be 'none', 'mistake' or 'temperature'",
    }.items():
        refused = client.post(
            "/api/v1/iterations", headers=admin.headers, json=BODY | {"rm": {"labeler_model": rm}}
        )
        assert refused.status_code == 422, refused.text
        assert needle in refused.json()["detail"], refused.text
    refused = client.post("/api/v1/iterations", headers=admin.headers, json=BODY | {"rm": {"labeler_lr": 0}})
    assert (
        refused.status_code == 422
        and "rm.labeler_lr: Input should be greater than 0" in refused.json()["detail"]
    )
    assert client.get("/api/v1/iterations", headers=admin.headers).json()["count"] == 1


def test_disagreement_selection_needs_a_parent_that_trained_an_ensemble(client, admin, db):
    single = client.post("/api/v1/iterations", headers=admin.headers, json=BODY).json()["id"]
    with db.session() as session:
        session.get(Iteration, single).status = "done"
        session.commit()
    asked = BODY | {"pair_selection": "disagreement", "parent_id": single}
    response = client.post("/api/v1/iterations", headers=admin.headers, json=asked)
    assert response.status_code == 422
    assert response.json()["detail"].startswith("pair_selection: disagreement needs the parent's RM")
    entropy = client.post(
        "/api/v1/iterations", headers=admin.headers, json=asked | {"pair_selection": "entropy"}
    )
    assert entropy.status_code == 202

    ensemble = BODY | {"rm": {"ensemble_size": 3}, "from_scratch": True}
    parent = client.post("/api/v1/iterations", headers=admin.headers, json=ensemble).json()["id"]
    with db.session() as session:
        session.get(Iteration, parent).status = "done"
        session.commit()
    child = client.post("/api/v1/iterations", headers=admin.headers, json=asked | {"parent_id": parent})
    assert child.status_code == 202, child.text
    detail = client.get(f"/api/v1/iterations/{child.json()['id']}", headers=admin.headers).json()
    assert detail["config"]["pair_selection"] == "disagreement" and detail["config"]["uniform_share"] == 0.25
    bad_share = client.post("/api/v1/iterations", headers=admin.headers, json=asked | {"uniform_share": 1.5})
    assert bad_share.status_code == 422 and "uniform_share" in bad_share.json()["detail"]


def test_unseen_tasks_are_some_of_the_iterations_tasks_and_not_all_of_them(client, admin):
    two = BODY | {"tasks": ["HandOver", "CatchUnderarm"]}
    for needle, body in {
        "unseen_tasks: 'Pen' is not one of this iteration's tasks": two | {"unseen_tasks": ["Pen"]},
        "unseen_tasks: each task at most once": two | {"unseen_tasks": ["CatchUnderarm", "CatchUnderarm"]},
        "unseen_tasks: every task is unseen": two | {"unseen_tasks": ["CatchUnderarm", "HandOver"]},
    }.items():
        response = client.post("/api/v1/iterations", headers=admin.headers, json=body)
        assert response.status_code == 422 and needle in response.text, response.text
    accepted = client.post(
        "/api/v1/iterations", headers=admin.headers, json=two | {"unseen_tasks": ["CatchUnderarm"]}
    )
    assert accepted.status_code == 202, accepted.text
    detail = client.get(f"/api/v1/iterations/{accepted.json()['id']}", headers=admin.headers).json()
    assert detail["config"]["unseen_tasks"] == ["CatchUnderarm"]
