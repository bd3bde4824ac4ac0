"""Camera presets and render settings for the hand scenes.

A clip is judged by a person who must see every finger of both hands and the object, so the default
camera is *fitted*: it looks at the bounding sphere of the moving geoms (fingers, palms, objects; not the
floor, the table or other geoms welded to the world) and backs off until that sphere fills the view
with a margin.  A task preset only fixes the viewing direction (azimuth, elevation) and, if wanted, the
distance or look-at point; what is left unset is fitted.  With ``fit="first"`` (the default) the camera
is fitted to the first stored frame (the reset pose), so every clip of a task gets nearly the same view,
which matters when two clips play side by side; ``fit="trajectory"`` fits the union over the clip
(objects that fly far away stay in view, at the price of a smaller picture); ``fit="model"`` uses the
model's ``qpos0`` only (identical framing for every clip of the task).

The geometry of the fit (bounding points, the hands' reach, camera axes) is in ``sim/camera_geometry.py``.
Nothing here creates a GL context: this module is safe to import anywhere.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Literal

import mujoco
import numpy as np

from sim.camera_geometry import (
    apply_pose,
    auto_azimuth,
    camera_axes,
    geom_spheres,
    hand_roots,
    reach_direction,
)

__all__ = [
    "CameraPreset",
    "DEFAULT_PRESET",
    "FitMode",
    "FittedCamera",
    "RenderConfig",
    "TASK_PRESETS",
    "camera_for_task",
    "fit_camera",
    "moving_geoms",
    "rest_pose",
]

FitMode = Literal["first", "trajectory", "model"]
Overlay = Literal["none", "counter", "bar", "both"]


@dataclass(frozen=True)
class RenderConfig:
    """Resolution, quality and lighting of a rendered frame.

    Costs measured on this 2-core machine (Mesa llvmpipe, two Shadow Hands + egg, 640x480):

    * ``msaa_samples=0`` (default): ~75 fps. ``4``: ~40 fps (4x multisampling halves throughput on the
      CPU rasteriser; edges are smoother).
    * ``shadows=True``: costs only when the scene has lights with ``castshadow``; the issue measured
      17 fps at ``shadow_size=1024`` and 8 fps at 4096 (vs 76 fps without).  Off by default.
    * ``reflections=True``: re-renders the scene mirrored for every reflective plane/box; off by default.

    ``width`` and ``height`` must be even (yuv420p video).  Sizes above the model's offscreen buffer are
    handled by the renderer (it enlarges the buffer on its private copy of the model).
    """

    width: int = 640
    height: int = 480
    msaa_samples: int = 0
    shadows: bool = False
    shadow_size: int = 1024
    reflections: bool = False
    skybox: bool = True
    fovy: float | None = None  # vertical field of view in degrees for the free camera; None = model's
    headlight_ambient: tuple[float, float, float] = (0.35, 0.35, 0.35)
    headlight_diffuse: tuple[float, float, float] = (0.55, 0.55, 0.55)
    headlight_specular: tuple[float, float, float] = (0.2, 0.2, 0.2)
    model_lights: bool = True  # keep the lights defined in the MJCF
    show_tendons: bool = False
    overlay: Overlay = "none"  # frame counter and/or progress bar drawn in a corner (cheap: GL text)

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0 or self.width % 2 or self.height % 2:
            raise ValueError(f"width and height must be positive and even, got {self.width}x{self.height}")
        if self.msaa_samples < 0:
            raise ValueError("msaa_samples must be >= 0")
        if self.overlay not in ("none", "counter", "bar", "both"):
            raise ValueError(f"overlay must be none, counter, bar or both, got {self.overlay!r}")


@dataclass(frozen=True)
class CameraPreset:
    """A free camera.  Unset fields (None) are fitted from the scene (see module docstring).

    ``azimuth``/``elevation`` are MuJoCo's free-camera angles in degrees (elevation < 0 looks down).
    ``azimuth=None`` looks perpendicular to the main horizontal axis of the moving geoms, which for two
    hands facing each other is the side view that shows both.
    """

    azimuth: float | None = None
    elevation: float = -25.0
    azimuth_offset: float = 0.0  # added to the azimuth (turns an auto side view into an oblique one)
    distance: float | None = None
    lookat: tuple[float, float, float] | None = None
    margin: float = 1.08  # >1 leaves room around the fitted bounding sphere
    fit: FitMode = "first"
    zoom: float = 1.0  # multiplies the fitted distance; < 1 moves closer

    def __post_init__(self) -> None:
        if self.fit not in ("first", "trajectory", "model"):
            raise ValueError(f"fit must be first, trajectory or model, got {self.fit!r}")
        if self.margin <= 0 or self.zoom <= 0:
            raise ValueError("margin and zoom must be > 0")


@dataclass(frozen=True)
class FittedCamera:
    """The resolved camera of a clip (all numbers, recorded in ``ClipInfo``)."""

    lookat: tuple[float, float, float]
    distance: float
    azimuth: float
    elevation: float
    fit_radius: float = 0.0
    fit_center: tuple[float, float, float] = field(default=(0.0, 0.0, 0.0))

    def to_mjv(self) -> mujoco.MjvCamera:
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.lookat[:] = self.lookat
        cam.distance = self.distance
        cam.azimuth = self.azimuth
        cam.elevation = self.elevation
        return cam


DEFAULT_PRESET = CameraPreset()

# Per-task viewing directions.  Keys are task ids as ``sim.list_tasks()`` spells them (lower-case match).
# The scenes put the two hands facing each other; the side view (auto azimuth) shows both palms and the
# object between them.  Tasks whose object sits on a table below the hands look down more steeply.
TASK_PRESETS: dict[str, CameraPreset] = {}


def _register_defaults() -> None:
    # hands facing each other along one axis (object passed or thrown between them): a raised oblique
    # view makes the 0.5-1 m gap shorter on screen, so the hands are drawn larger than from the side
    facing = CameraPreset(elevation=-35.0, azimuth_offset=30.0, margin=1.05)
    # hands side by side, fingers pointing the same way: from the fingertip side, looking down
    abreast = CameraPreset(elevation=-45.0, margin=1.05)
    single = CameraPreset(elevation=-45.0, azimuth_offset=90.0, margin=1.05)  # fingertips towards us
    table = CameraPreset(elevation=-40.0, margin=1.05)
    # the static bucket is not among the fitted (moving) geoms: a wider margin keeps it in the frame
    bucket = CameraPreset(elevation=-40.0, margin=1.2)
    # the switches' static bases are not fitted either, only their levers: steeper and wider
    switch = CameraPreset(elevation=-50.0, margin=1.25)
    # the door stands between the hands and where their fingers point (the fitted side view would
    # look at it from behind): from the hands' side (+x), oblique, over the shoulders of the hands
    door = CameraPreset(azimuth=200.0, elevation=-30.0, margin=1.15)
    # DoorCloseOutward's hands work beside the leaves that stand open towards −x: from −x and above,
    # looking into the open leaves, so that both hands' fingers show beside the posts (level from
    # +x the leaves hide the fingers)
    door_behind = CameraPreset(azimuth=0.0, elevation=-35.0, margin=1.15)
    # Kettle: the kettle and the bucket stand on a low table (0.4 m) well below the hands: steeper and
    # wider than the table view, which cuts them off at the bottom edge
    kettle = CameraPreset(elevation=-50.0, margin=1.25)
    # ReOrientation: two palm-up hands 1.15 m apart, each with its cube and its goal marker above it;
    # HandOver's raised oblique view, wider so that the far side of either hand stays in the frame
    facing_wide = CameraPreset(elevation=-35.0, azimuth_offset=30.0, margin=1.25)
    side = CameraPreset(elevation=-30.0, margin=1.05)
    # a small object lying on the table well below the hands (Pen, Scissors): the side view cuts it
    # off at the bottom edge; steeper and wider keeps it and both hands in the frame
    loose = CameraPreset(elevation=-45.0, margin=1.2)
    groups: list[tuple[CameraPreset, tuple[str, ...]]] = [
        (
            facing,
            (
                "HandOver",
                "CatchUnderarm",
                "CatchOver2Underarm",
                "TwoCatchUnderarm",
                "CatchUnderarmPen",
                "LiftUnderarm",
            ),
        ),
        (abreast, ("CatchAbreast", "CatchAbreastPen", "TwoCatchAbreast")),
        (single, ("ShadowHand",)),
        (facing_wide, ("ReOrientation",)),
        (table, ("PushBlock", "BlockStack", "SwingCup")),
        (kettle, ("Kettle",)),
        (bucket, ("GraspAndPlace", "GraspAndPlaceEgg")),
        (switch, ("Switch",)),
        (side, ("BottleCap",)),
        (loose, ("Pen", "Scissors")),
        (door, ("DoorOpenInward", "DoorOpenOutward", "DoorCloseInward")),
        (door_behind, ("DoorCloseOutward",)),
    ]
    for preset, names in groups:
        for name in names:
            TASK_PRESETS[name] = preset
            TASK_PRESETS["ShadowHand" + name] = preset


_register_defaults()


def _norm_task(task: str) -> str:
    return "".join(ch for ch in task.lower() if ch.isalnum())


def camera_for_task(task: str | None, overrides: Mapping[str, CameraPreset] | None = None) -> CameraPreset:
    """The preset of ``task`` (case, ``-`` and ``_`` ignored; a ``-v0`` style suffix is ignored too);
    the fitted default for an unknown task, so every registered task gets a view that shows the hands."""
    if task is None:
        return DEFAULT_PRESET
    table = {_norm_task(k): v for k, v in {**TASK_PRESETS, **(overrides or {})}.items()}
    key = _norm_task(task)
    if key in table:
        return table[key]
    base = key.rstrip("0123456789")
    if base.endswith("v") and base[:-1] in table:
        return table[base[:-1]]
    return DEFAULT_PRESET


def moving_geoms(model: mujoco.MjModel) -> np.ndarray:
    """Ids of the visible geoms that can move: not welded to the world body (or on a mocap body),
    visual groups 0-2, not fully transparent, not planes/heightfields.  These are what must stay in view."""
    ids: list[int] = []
    for g in range(model.ngeom):
        body = int(model.geom_bodyid[g])
        if int(model.body_weldid[body]) == 0 and int(model.body_mocapid[body]) < 0:
            continue
        if int(model.geom_group[g]) > 2:
            continue
        if int(model.geom_type[g]) in (mujoco.mjtGeom.mjGEOM_PLANE, mujoco.mjtGeom.mjGEOM_HFIELD):
            continue
        mat = int(model.geom_matid[g])
        alpha = float(model.mat_rgba[mat, 3]) if mat >= 0 else float(model.geom_rgba[g, 3])
        if alpha <= 0.0:
            continue
        ids.append(g)
    return np.asarray(ids, dtype=np.int64)


def rest_pose(model: mujoco.MjModel) -> np.ndarray:
    """The model's own initial pose: keyframe 0 if the MJCF has keyframes, else ``qpos0``."""
    if model.nkey:
        return np.array(model.key_qpos[0], dtype=np.float64)
    return np.array(model.qpos0, dtype=np.float64)


def fit_camera(
    model: mujoco.MjModel,
    preset: CameraPreset = DEFAULT_PRESET,
    qpos: np.ndarray | None = None,
    *,
    aspect: float = 4.0 / 3.0,
    fovy: float | None = None,
    mocap_pos: np.ndarray | None = None,
    mocap_quat: np.ndarray | None = None,
    max_samples: int = 32,
) -> FittedCamera:
    """Resolve ``preset`` into concrete numbers for ``model``.

    ``qpos`` is ``[nq]`` or ``[H, nq]`` (the stored sequence); which frames are fitted follows
    ``preset.fit``.  ``fovy`` defaults to the model's ``vis.global_.fovy``.  Deterministic.
    """
    data = mujoco.MjData(model)
    poses: list[tuple[np.ndarray, np.ndarray | None, np.ndarray | None]] = []
    seq = None if qpos is None else np.atleast_2d(np.asarray(qpos, dtype=np.float64))
    if seq is not None and seq.shape[1] != model.nq:
        raise ValueError(f"qpos has {seq.shape[1]} columns, model nq is {model.nq}")
    mp = None if mocap_pos is None else np.asarray(mocap_pos, dtype=np.float64)
    mq = None if mocap_quat is None else np.asarray(mocap_quat, dtype=np.float64)

    def _at(arr: np.ndarray | None, i: int) -> np.ndarray | None:
        if arr is None:
            return None
        return arr[i] if arr.ndim == 3 else arr

    if preset.fit == "model" or seq is None or len(seq) == 0:
        key = model.nkey > 0
        poses.append(
            (
                rest_pose(model),
                np.array(model.key_mpos[0]).reshape(-1, 3) if key and model.nmocap else None,
                np.array(model.key_mquat[0]).reshape(-1, 4) if key and model.nmocap else None,
            )
        )
    elif preset.fit == "first":
        poses.append((seq[0], _at(mp, 0), _at(mq, 0)))
    else:
        idx = np.unique(np.linspace(0, len(seq) - 1, num=min(max_samples, len(seq))).round().astype(int))
        poses.extend((seq[i], _at(mp, int(i)), _at(mq, int(i))) for i in idx)

    geoms = moving_geoms(model)
    all_c: list[np.ndarray] = []
    all_r: list[np.ndarray] = []
    for q, p, r in poses:
        apply_pose(model, data, q, p, r)
        if len(geoms):
            c, rad = geom_spheres(model, data, geoms)
        else:  # a static scene: fall back to MuJoCo's own statistics
            c = np.array([model.stat.center], dtype=np.float64)
            rad = np.array([max(float(model.stat.extent) * 0.5, 1e-3)])
        all_c.append(c)
        all_r.append(rad)
    centers = np.concatenate(all_c)
    radii = np.concatenate(all_r)
    lo = (centers - radii[:, None]).min(axis=0)
    hi = (centers + radii[:, None]).max(axis=0)
    center = 0.5 * (lo + hi)
    # tight bounding sphere of the spheres around the box centre
    radius = float(np.max(np.linalg.norm(centers - center, axis=1) + radii))

    if preset.azimuth is not None:
        azimuth = float(preset.azimuth)
    else:
        # the direction comes from the hands alone (articulated trees), in the first pose: objects
        # and goal markers are placed at random on reset, hands are not, so every clip of a task
        # is seen from the same side
        apply_pose(model, data, *poses[0])
        hands = geoms[np.isin(model.body_rootid[model.geom_bodyid[geoms]], hand_roots(model))]
        pts = geom_spheres(model, data, hands)[0] if len(hands) else centers
        azimuth = auto_azimuth(pts[:, :2], np.ones(len(pts)))
        # of the two side views, take the one the fingers point towards (palms and fingertips in view,
        # not the backs of the forearms); undecided when the hands point at each other
        reach = reach_direction(model, data)
        view = np.array([math.cos(math.radians(azimuth)), math.sin(math.radians(azimuth))])
        if float(view @ reach) > 0.05:
            azimuth = azimuth - 180.0 if azimuth > 0 else azimuth + 180.0
    azimuth = float((azimuth + preset.azimuth_offset + 180.0) % 360.0 - 180.0)
    elevation = float(preset.elevation)
    fy = math.radians(fovy if fovy is not None else float(model.vis.global_.fovy))
    ty = math.tan(fy / 2.0) / preset.margin
    tx = math.tan(fy / 2.0) * aspect / preset.margin
    fwd, up, right = camera_axes(azimuth, elevation)
    if preset.lookat is not None:
        look = np.asarray(preset.lookat, dtype=np.float64)
    else:
        # centre the projected extents of the spheres in the picture (not the 3-D box centre): an
        # elongated arrangement (two hands side by side) then fills the wide axis of the frame
        rel = centers - center
        x, y = rel @ right, rel @ up
        xc = 0.5 * (np.max(x + radii) + np.min(x - radii))
        yc = 0.5 * (np.max(y + radii) + np.min(y - radii))
        look = center + xc * right + yc * up
    lookat = (float(look[0]), float(look[1]), float(look[2]))
    if preset.distance is not None:
        distance = float(preset.distance)
    else:
        rel = centers - look
        x, y, z = np.abs(rel @ right), np.abs(rel @ up), rel @ fwd
        # a sphere at depth D + z fits when |x| + r <= tan(half fov) * (D + z - r), per image axis
        need = np.maximum((x + radii) / tx, (y + radii) / ty) + radii - z
        distance = float(np.max(need)) * preset.zoom
        distance = max(distance, 4.0 * float(model.vis.map.znear) * float(model.stat.extent))
    return FittedCamera(
        lookat=(lookat[0], lookat[1], lookat[2]),
        distance=distance,
        azimuth=azimuth,
        elevation=elevation,
        fit_radius=radius,
        fit_center=(float(center[0]), float(center[1]), float(center[2])),
    )


def with_overrides(preset: CameraPreset, **kw: object) -> CameraPreset:
    """``dataclasses.replace`` for presets (kept for symmetry with ``RenderConfig``)."""
    return replace(preset, **kw)  # type: ignore[arg-type]
