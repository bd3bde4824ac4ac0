"""Trajectory uploads and who may see a trajectory."""

from __future__ import annotations

import io
import math
import re
import uuid
import zipfile
from dataclasses import dataclass

import numpy as np
from sqlalchemy.orm import Session

from server.artifacts import ArtifactStore
from server.db.base import utcnow
from server.db.models import Role, Trajectory, VideoStatus
from server.db.session import begin_write
from server.repositories import leases as leases_repo
from server.repositories import trajectories as trajectories_repo
from server.repositories.users import Principal
from server.services.errors import Invalid
from server.services.videos import DEFAULT_FPS, probe_video

TASK_PATTERN = re.compile(r"^[A-Za-z][A-Za-z0-9_-]{0,63}$")
JOINTS_PER_HAND = 24
FINGER_ACTIONS_PER_HAND = 20
UNIT_RANGE_ARRAYS = ("joint_pos", "actions")
"""Arrays the contract (README, docs/teachers.md) puts in [-1, 1]: joint positions scaled by the
joint limits and the finger actions, as the sim clips them. The reward model reads them as such."""


@dataclass(frozen=True)
class ValidatedArrays:
    length: int
    n_hands: int
    success: bool | None
    episode_return: float | None


DEFAULT_MAX_NPZ_BYTES = 1 << 30


def _check_npz_members(data: bytes, max_uncompressed_bytes: int) -> None:
    """Every member is a ``.npy`` and the members unpack to at most ``max_uncompressed_bytes``,
    read from the zip directory before anything is decompressed (a small upload can unpack huge)."""
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as archive:
            members = archive.infolist()
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as exc:
        raise Invalid(f"arrays: not a readable .npz file ({exc.__class__.__name__})") from None
    for member in members:
        if not member.filename.endswith(".npy"):
            raise Invalid(f"arrays: member {member.filename[:80]!r} is not a .npy array")
    unpacked = sum(member.file_size for member in members)
    if unpacked > max_uncompressed_bytes:
        raise Invalid(
            f"arrays: unpacks to {unpacked} bytes, more than the {max_uncompressed_bytes} allowed "
            "(DEXPREFS_MAX_NPZ_UNCOMPRESSED_MB)"
        )


def validate_arrays(data: bytes, max_uncompressed_bytes: int = DEFAULT_MAX_NPZ_BYTES) -> ValidatedArrays:
    """Check an uploaded ``.npz`` against the contract; raise Invalid naming the first problem."""
    _check_npz_members(data, max_uncompressed_bytes)
    try:
        archive = np.load(io.BytesIO(data), allow_pickle=False)
        arrays = {name: archive[name] for name in archive.files}
    except NotImplementedError as exc:  # zipfile: a compression method it cannot read
        raise Invalid(f"arrays: unsupported zip compression ({exc})") from None
    except (ValueError, OSError, zipfile.BadZipFile, EOFError, AttributeError, KeyError) as exc:
        raise Invalid(f"arrays: not a readable .npz file ({exc.__class__.__name__})") from None
    for name, value in arrays.items():
        # numpy hands back raw bytes for a member without the .npy header
        if not isinstance(value, np.ndarray):
            raise Invalid(f"arrays: member {name[:80]!r} is not a readable .npy array")
        if value.dtype.kind in "fc" and not np.all(np.isfinite(value)):
            raise Invalid(f"arrays: {name[:80]} contains NaN or infinite values")

    for name in ("joint_pos", "actions"):
        if name not in arrays:
            raise Invalid(f"arrays: missing {name!r} (found: {sorted(arrays) or 'nothing'})")
    joint_pos, actions = arrays["joint_pos"], arrays["actions"]
    _expect_float(joint_pos, "joint_pos")
    _expect_float(actions, "actions")
    if joint_pos.ndim != 3 or joint_pos.shape[2] != JOINTS_PER_HAND or joint_pos.shape[1] not in (1, 2):
        raise Invalid(
            f"arrays: joint_pos must have shape [H, n_hands (1 or 2), 24], got {list(joint_pos.shape)}"
        )
    length, n_hands = joint_pos.shape[0], joint_pos.shape[1]
    if length < 1:
        raise Invalid("arrays: joint_pos has no steps (H = 0)")
    if actions.shape != (length, n_hands, FINGER_ACTIONS_PER_HAND):
        raise Invalid(
            f"arrays: actions must have shape [H, n_hands, 20] = {[length, n_hands, 20]} to match joint_pos, "
            f"got {list(actions.shape)}"
        )
    for name in UNIT_RANGE_ARRAYS:
        _expect_unit_range(arrays[name], name)
    for name in ("qpos", "qvel"):
        if name in arrays:
            _expect_float(arrays[name], name)
            if arrays[name].ndim != 2 or arrays[name].shape[0] != length:
                raise Invalid(
                    f"arrays: {name} must have shape [H={length}, n], got {list(arrays[name].shape)}"
                )
    episode_return = None
    if "reward" in arrays:
        reward = arrays["reward"]
        _expect_float(reward, "reward")
        if reward.shape != (length,):
            raise Invalid(f"arrays: reward must have shape [H] = [{length}], got {list(reward.shape)}")
        with np.errstate(over="ignore"):  # an overflowing sum is refused just below
            episode_return = float(reward.sum(dtype=np.float64))
        if not math.isfinite(episode_return):  # finite steps can still overflow the sum
            raise Invalid("arrays: reward sums to a non-finite episode return")
    success = None
    if "success" in arrays:
        flags = arrays["success"]
        if flags.shape not in ((length,), ()):
            raise Invalid(
                f"arrays: success must have shape [H] = [{length}] or be a scalar, got {list(flags.shape)}"
            )
        if flags.dtype.kind not in "biuf":
            raise Invalid(f"arrays: success must be boolean or 0/1, got dtype {flags.dtype}")
        success = bool(np.any(flags))
    return ValidatedArrays(int(length), int(n_hands), success, episode_return)


def _expect_float(array: np.ndarray, name: str) -> None:
    """``array`` is of a real number type (finiteness is checked for every member on loading)."""
    if array.dtype.kind not in "fiu":
        raise Invalid(f"arrays: {name} must be numeric, got dtype {array.dtype}")


def _expect_unit_range(array: np.ndarray, name: str) -> None:
    """``array`` (finite, numeric, [H, ...]) lies in [-1, 1]; else Invalid with the worst value."""
    magnitude = np.abs(array)
    worst = np.unravel_index(int(np.argmax(magnitude)), array.shape)
    if magnitude[worst] > 1:
        raise Invalid(
            f"arrays: {name} must lie in [-1, 1], found {array[worst].item():.6g} at step {int(worst[0])}"
        )


def video_suffix(data: bytes) -> str:
    """``.mp4`` or ``.webm`` from the file's own header (the client's content type is not trusted)."""
    if len(data) >= 12 and data[4:8] == b"ftyp":
        return ".mp4"
    if data[:4] == b"\x1a\x45\xdf\xa3" and b"webm" in data[:64]:
        return ".webm"
    raise Invalid("video: not an MP4 or WebM file")


def create_uploaded(
    session: Session,
    store: ArtifactStore,
    task: str,
    policy_name: str | None,
    arrays: bytes,
    video: bytes | None,
    max_uncompressed_bytes: int = DEFAULT_MAX_NPZ_BYTES,
    fps: float = DEFAULT_FPS,
) -> Trajectory:
    """Validate (the arrays against the contract; the video, played at ``fps``, against their H),
    then store files and row together; on any failure nothing is left behind."""
    if not TASK_PATTERN.match(task):
        raise Invalid("task: must start with a letter and use only letters, digits, '_' or '-' (at most 64)")
    if policy_name is not None and not (1 <= len(policy_name) <= 128):
        raise Invalid("policy: must be 1 to 128 characters")
    checked = validate_arrays(arrays, max_uncompressed_bytes)
    suffix = None
    if video is not None:
        suffix = video_suffix(video)
        probe_video(video, suffix, checked.length, fps)

    staging = f"uploads/{uuid.uuid4().hex}"
    store.write_bytes(f"{staging}/arrays.npz", arrays)
    if video is not None:
        store.write_bytes(f"{staging}/video{suffix}", video)
    folder = None
    try:
        begin_write(session)
        policy = trajectories_repo.external_policy(session, policy_name, task) if policy_name else None
        trajectory = trajectories_repo.add(
            session,
            Trajectory(
                task=task,
                policy_id=policy.id if policy else None,
                length=checked.length,
                n_hands=checked.n_hands,
                success=checked.success,
                episode_return=checked.episode_return,
                npz_path="",
                video_status=VideoStatus.ready if video is not None else VideoStatus.none,
                created_at=utcnow(),
            ),
        )
        folder = f"trajectories/{trajectory.id}"
        store.move_in(store.path(f"{staging}/arrays.npz"), f"{folder}/arrays.npz")
        trajectory.npz_path = f"{folder}/arrays.npz"
        if video is not None:
            store.move_in(store.path(f"{staging}/video{suffix}"), f"{folder}/video{suffix}")
            trajectory.video_path = f"{folder}/video{suffix}"
        session.commit()
    except BaseException:
        session.rollback()
        if folder is not None:
            store.delete_tree(folder)
        raise
    finally:
        store.delete_tree(staging)
    return trajectory


def may_view(session: Session, user: Principal, trajectory_id: int) -> bool:
    """Admins see every trajectory; a labeler only the two of the pair they hold right now."""
    if user.role == Role.admin:
        return True
    return leases_repo.holds_trajectory(session, user.id, trajectory_id, utcnow())
