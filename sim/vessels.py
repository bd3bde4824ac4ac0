"""Vessels built from MJCF primitives: GraspAndPlace's static bucket and LiftUnderarm's pot.

Bi-DexHands loads both from SAPIEN PartNet-Mobility meshes (``mjcf/bucket/100454``,
``mjcf/pot``); here they are boxes and a cylinder, so every contact is primitive-primitive
(no mesh collisions, as MJX / MuJoCo Warp want).

- The bucket is five static boxes on a body welded to the world (a floor and four walls, open at
  the top): 0.13 m square outside, 0.11 m inside, 0.10 m tall. The mesh bucket is round, about
  0.115 m across; a square one of that size holds the 0.05 m cube and the egg with ~3 cm to spare.
  Its body frame, the point the tasks measure the object to, is 0.05 m above its bottom
  (`BUCKET_POINT_HEIGHT`), where the fork's mesh link origin is (~0.053 m above the mesh bottom).
- The pot is one free body: a solid cylinder (radius 0.1 m, 0.12 m tall) and two box handles
  centred at ±0.15 m along its y axis and +0.06 m up, the handle points of Bi-DexHands'
  ``shadow_hand_lift_underarm.py``. Its frame is 0.05 m above its bottom, so it stands on
  LiftUnderarm's 0.4 m table with its frame at the task's start height 0.45 m. Density 1000 as the
  fork's ``object_asset_options`` (about 4 kg: the mesh pot's convex hull would be heavier still).
  The mesh's lid (a slide joint 0..0.06 m) is left out: the task never reads it.
"""

from __future__ import annotations

import mujoco

BOX = mujoco.mjtGeom.mjGEOM_BOX
FRICTION = [1.0, 0.005, 0.0001]

BUCKET_HALF_WIDTH = 0.065
"""Half the bucket's outer width (m)."""
BUCKET_WALL = 0.01
"""Wall and floor thickness (m)."""
BUCKET_HEIGHT = 0.10
"""Outer height, floor included (m)."""
BUCKET_POINT_HEIGHT = 0.05
"""Height of the bucket's frame above its bottom (m); its inner floor is at −0.04 in that frame."""
BUCKET_RGBA = (0.25, 0.45, 0.75, 1.0)

POT_RADIUS = 0.1
POT_HALF_HEIGHT = 0.06
POT_BOTTOM = -0.05
"""Bottom of the pot in its own frame (m): the frame is 0.05 m above the base."""
POT_HANDLE_OFFSETS = ((0.0, 0.15, 0.06), (0.0, -0.15, 0.06))
"""Bi-DexHands' right and left handle points in the pot frame (the right one is on +y)."""
POT_HANDLE_HALF = (0.03, 0.045, 0.01)
"""Half extents of a handle box (m): 6 cm wide, reaching from the wall to 0.195 m, 2 cm thick."""
POT_DENSITY = 1000.0
POT_RGBA = (0.62, 0.64, 0.68, 1.0)


def add_bucket(scene: mujoco.MjSpec, pos: tuple[float, float, float]) -> None:
    """A static open-top bucket with its frame at ``pos`` (its bottom `BUCKET_POINT_HEIGHT` lower). Its
    geoms collide with the objects and the hands, like the table."""
    body = scene.worldbody.add_body(name="bucket", pos=list(pos))
    w, t, h = BUCKET_HALF_WIDTH, BUCKET_WALL, BUCKET_HEIGHT
    mid = 0.5 * h - BUCKET_POINT_HEIGHT  # wall centres: the walls run from the bottom to the rim
    parts = {
        "floor": ((w, w, 0.5 * t), (0.0, 0.0, 0.5 * t - BUCKET_POINT_HEIGHT)),
        "wall_px": ((0.5 * t, w, 0.5 * h), (w - 0.5 * t, 0.0, mid)),
        "wall_nx": ((0.5 * t, w, 0.5 * h), (-(w - 0.5 * t), 0.0, mid)),
        "wall_py": ((w - t, 0.5 * t, 0.5 * h), (0.0, w - 0.5 * t, mid)),
        "wall_ny": ((w - t, 0.5 * t, 0.5 * h), (0.0, -(w - 0.5 * t), mid)),
    }
    for part, (size, at) in parts.items():
        body.add_geom(
            name=f"bucket_{part}", type=BOX, size=list(size), pos=list(at), rgba=list(BUCKET_RGBA),
            condim=4, contype=1, conaffinity=1, friction=FRICTION,
        )  # fmt: skip


def add_pot_geoms(body: mujoco.MjsBody, name: str, collide: bool) -> None:
    """The pot's cylinder and two handles on ``body`` (geoms ``name``, ``{name}_handle_r/l``).

    ``collide=False`` gives the visual-only goal marker: half transparent, 0.01 kg, no contacts.
    """
    r, g, b, _ = POT_RGBA
    if collide:
        extra: dict[str, object] = {
            "density": POT_DENSITY, "rgba": [r, g, b, 1.0], "condim": 4, "contype": 1, "conaffinity": 1,
            "friction": FRICTION,
        }  # fmt: skip
    else:
        extra = {"mass": 0.01 / 3, "rgba": [r, g, b, 0.35], "contype": 0, "conaffinity": 0, "group": 2}
    body.add_geom(
        name=name, type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[POT_RADIUS, POT_HALF_HEIGHT, 0.0],
        pos=[0.0, 0.0, POT_BOTTOM + POT_HALF_HEIGHT], **extra,
    )  # fmt: skip
    for side, offset in zip("rl", POT_HANDLE_OFFSETS, strict=True):
        body.add_geom(
            name=f"{name}_handle_{side}", type=BOX, size=list(POT_HANDLE_HALF), pos=list(offset), **extra
        )
