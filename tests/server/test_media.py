from __future__ import annotations

from tests.conftest import mp4_clip


def test_video_url_supports_range_requests_without_login(client, make_user, make_batch):
    make_batch(n_pairs=1)
    labeler = make_user("labeler")
    url = client.get("/api/v1/pairs/next", headers=labeler.headers).json()["left"]["video_url"]
    assert not client.cookies  # the signed URL alone opens it: no cookie, no Authorization header
    full = client.get(url)
    assert full.status_code == 200 and full.content == mp4_clip(12)  # what make_batch uploads
    assert full.headers["content-type"] == "video/mp4" and full.headers["accept-ranges"] == "bytes"
    part = client.get(url, headers={"Range": "bytes=4-11"})
    assert part.status_code == 206 and part.content == b"ftypisom"
    assert part.headers["content-range"] == f"bytes 4-11/{len(mp4_clip(12))}"


def test_tampered_missing_or_escaping_media_paths_are_refused(client, admin, upload):
    trajectory = upload()
    detail = client.get(f"/api/v1/trajectories/{trajectory}", headers=admin.headers).json()
    path, query = detail["video_url"].split("?")
    assert client.get(path).status_code == 401
    assert client.get(f"{path}?{query.replace('sig=', 'sig=0')}").status_code == 403
    assert client.get(f"{path}?{query.replace('sig=', 'sig=%C3%85%0A')}").status_code == 403  # was a 500
    other = path.replace(f"/{trajectory}/", f"/{trajectory + 1}/")
    assert client.get(f"{other}?{query}").status_code == 403
    assert client.get(path, headers=admin.headers).status_code == 200  # admins need no signature
    for escape in (
        "/media/../../etc/passwd",
        "/media/%2e%2e/%2e%2e/etc/passwd",
        "/media/trajectories/../../secret_key",
        "/media/%00",
        "/media/trajectories/%00/video.mp4",
    ):
        assert client.get(escape, headers=admin.headers).status_code == 404
