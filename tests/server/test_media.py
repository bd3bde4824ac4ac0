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


def test_a_media_url_is_the_same_within_its_expiry_step_and_lives_at_least_its_lifetime(monkeypatch):
    from urllib.parse import parse_qs, urlsplit

    from server.security import media_expiry_step, sign_media_path, verify_media_signature

    assert [media_expiry_step(s) for s in (60, 7200, 100_000)] == [15, 300, 300]
    now = [1_000_000_000.5]
    monkeypatch.setattr("server.security.time.time", lambda: now[0])

    def expiry(url: str) -> tuple[int, str]:
        query = parse_qs(urlsplit(url).query)
        return int(query["expires"][0]), query["sig"][0]

    first = sign_media_path("trajectories/1/video.mp4", "s" * 32, 7200)
    now[0] += 100  # a second serve of the same lease, a reload
    assert sign_media_path("trajectories/1/video.mp4", "s" * 32, 7200) == first
    expires, sig = expiry(first)
    assert expires % 300 == 0 and 7200 <= expires - 1_000_000_000.5 < 7200 + 300
    assert verify_media_signature("trajectories/1/video.mp4", expires, sig, "s" * 32)
    now[0] += 300  # the next step: a new URL, the old one still valid until its own expiry
    assert expiry(sign_media_path("trajectories/1/video.mp4", "s" * 32, 7200))[0] == expires + 300
    assert verify_media_signature("trajectories/1/video.mp4", expires, sig, "s" * 32)
    now[0] = expires + 1
    assert not verify_media_signature("trajectories/1/video.mp4", expires, sig, "s" * 32)
