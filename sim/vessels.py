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
- SwingCup's cup (`add_cup`) is one free body too: a solid cylinder (radius 0.045 m, 0.12 m tall)
  standing on its frame (the bottom centre), a visual dark disc on top for the opening, and two
  handles on opposite sides along its local ±x, each a vertical capsule bar 0.085 m from the axis
  held by two standoff boxes, with a 0.032 m gap to the wall for fingers to hook into. The task
  points are the bars' centres (`CUP_HANDLE_POINT`). Density 500 as the fork's
  ``object_asset_options`` (0.39 kg). The URDF's prismatic joint (0..0.108 m) is left out: the task
  never reads it.
- Kettle's kettle (`add_kettle`) is one free body: a solid cylinder (radius 0.07 m, 0.14 m tall) with
  its frame 0.1 m above its bottom (so that it stands on Kettle's 0.4 m table with its frame at the
  fork's start height 0.5 m), a visual lid and knob on top, a handle on its local +x (a vertical
  capsule bar 0.15 m from the axis, held by two standoff boxes, a 0.07 m gap to the wall) and a spout
  on −x (two capsules: steeply up from the wall, then nearly level out to its tip 0.2 m out and
  0.07 m up, `KETTLE_SPOUT_BEND`). The task points are
  Bi-DexHands' handle (frame + 0.15 m along x: the bar's centre) and spout (frame − 0.2 m along x,
  + 0.07 m along z: the spout's tip), `KETTLE_HANDLE_POINT` and `KETTLE_SPOUT_POINT`. Density 500 as the
  fork's ``object_asset_options`` (1.15 kg). The mesh's lid (a slide joint 0..0.032 m) is left out: the
  task never reads it. Kettle's bucket is `add_bucket` with ``free=True``.
"""

from __future__ import annotations

import mujoco

from sim.articulated import add_point_sensor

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
BUCKET_MOUTH_HEIGHT = BUCKET_HEIGHT - BUCKET_POINT_HEIGHT
"""Height of the loose bucket's task point (the centre of its opening, at the rim) above its frame (m)."""
BUCKET_FREE_DENSITY = 500.0
"""Density of the loose bucket (Kettle; the fork's ``bucket_asset_options``): 0.32 kg."""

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


def add_bucket(scene: mujoco.MjSpec, pos: tuple[float, float, float], free: bool = False) -> None:
    """An open-top bucket with its frame at ``pos`` (its bottom `BUCKET_POINT_HEIGHT` lower). Its
    geoms collide with the objects and the hands, like the table.

    ``free=False``: welded to the world (GraspAndPlace). ``free=True`` (Kettle): loose, on the free
    joint ``bucket:joint``, density `BUCKET_FREE_DENSITY`, with the task point ``bucket:point`` at the
    centre of its opening (`BUCKET_MOUTH_HEIGHT` above its frame; a site with a ``framepos`` sensor of
    the same name).
    """
    body = scene.worldbody.add_body(name="bucket", pos=list(pos))
    extra: dict[str, float] = {}
    if free:
        body.add_freejoint(name="bucket:joint")
        extra["density"] = BUCKET_FREE_DENSITY
        body.add_site(
            name="bucket:point", pos=[0.0, 0.0, BUCKET_MOUTH_HEIGHT], size=[0.005, 0.0, 0.0], group=3
        )
        add_point_sensor(scene, "bucket:point")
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
            condim=4, contype=1, conaffinity=1, friction=FRICTION, **extra,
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


CUP_RADIUS = 0.045
CUP_HALF_HEIGHT = 0.06
"""The cup cylinder: radius 0.045 m, 0.12 m tall, standing on its frame (the bottom centre)."""
CUP_HANDLE_POINT = (0.085, 0.0, 0.06)
"""The right handle's task point (its bar's centre) in the cup frame; the left one is at −x."""
CUP_HANDLE_RADIUS = 0.008
CUP_HANDLE_HALF_LENGTH = 0.035
CUP_STANDOFF_Z = 0.025
"""The standoffs join the wall to the bar ±0.025 m above and below the task point."""
CUP_DENSITY = 500.0
CUP_RGBA = (0.92, 0.9, 0.85, 1.0)
CUP_INSIDE_RGBA = (0.35, 0.22, 0.15, 1.0)
CUP_HANDLE_RGBA = (0.2, 0.45, 0.75, 1.0)


def add_cup(
    scene: mujoco.MjSpec, name: str, pos: tuple[float, float, float], quat: tuple[float, ...]
) -> None:
    """A free cup ``name`` (free joint ``{name}:joint``) with its frame (the bottom centre) at ``pos``
    / ``quat`` (wxyz): the cylinder ``{name}``, the handles ``{name}:handle0`` on its local +x and
    ``{name}:handle1`` on −x, task points ``{name}:point0`` / ``{name}:point1`` at the bars' centres
    (sites with ``framepos`` sensors of the same names)."""
    body = scene.worldbody.add_body(name=name, pos=list(pos), quat=list(quat))
    body.add_freejoint(name=f"{name}:joint")
    common = {"condim": 4, "contype": 1, "conaffinity": 1, "friction": FRICTION, "density": CUP_DENSITY}
    body.add_geom(
        name=name, type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[CUP_RADIUS, CUP_HALF_HEIGHT, 0.0],
        pos=[0.0, 0.0, CUP_HALF_HEIGHT], rgba=list(CUP_RGBA), **common,
    )  # fmt: skip
    body.add_geom(
        name=f"{name}:inside", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[CUP_RADIUS - 0.006, 0.001, 0.0],
        pos=[0.0, 0.0, 2.0 * CUP_HALF_HEIGHT], rgba=list(CUP_INSIDE_RGBA), contype=0, conaffinity=0,
        mass=0.0,
    )  # fmt: skip
    hx, _, hz = CUP_HANDLE_POINT
    stand = 0.5 * (hx - CUP_RADIUS)  # half the distance from the wall to the bar's axis
    for k, sign in enumerate((1.0, -1.0)):
        point = [sign * hx, 0.0, hz]
        body.add_geom(
            name=f"{name}:handle{k}", type=mujoco.mjtGeom.mjGEOM_CAPSULE,
            size=[CUP_HANDLE_RADIUS, CUP_HANDLE_HALF_LENGTH, 0.0], pos=point, rgba=list(CUP_HANDLE_RGBA),
            **common,
        )  # fmt: skip
        for j, zsign in enumerate((1.0, -1.0)):
            body.add_geom(
                name=f"{name}:standoff{k}{j}", type=BOX, size=[stand, 0.006, 0.006],
                pos=[sign * (CUP_RADIUS + stand), 0.0, hz + zsign * CUP_STANDOFF_Z],
                rgba=list(CUP_HANDLE_RGBA), **common,
            )  # fmt: skip
        body.add_site(name=f"{name}:point{k}", pos=point, size=[0.005, 0.0, 0.0], group=3)
        add_point_sensor(scene, f"{name}:point{k}")


KETTLE_RADIUS = 0.07
KETTLE_BOTTOM = -0.1
KETTLE_TOP = 0.04
"""The kettle cylinder: radius 0.07 m, from 0.1 m below its frame to 0.04 m above it."""
KETTLE_HANDLE_POINT = (0.15, 0.0, 0.0)
"""Bi-DexHands' kettle handle point (frame + 0.15 m along x), the handle bar's centre."""
KETTLE_SPOUT_POINT = (-0.2, 0.0, 0.07)
"""Bi-DexHands' spout point (frame − 0.2 m along x, + 0.07 m along z), the spout's tip."""
KETTLE_SPOUT_ROOT = (-0.06, 0.0, -0.04)
"""Where the spout's rising capsule leaves the kettle's wall (inside it by 0.01 m)."""
KETTLE_SPOUT_BEND = (-0.13, 0.0, 0.06)
"""Where the spout turns from rising steeply (55°) to nearly level (8°) out to its tip, so that a
bucket's rim passes under its outer part: with the bucket's opening 0.03 m under the tip (success),
the rim clears the spout by 0.01 m."""
KETTLE_SPOUT_RADIUS = 0.012
KETTLE_HANDLE_RADIUS = 0.009
KETTLE_HANDLE_HALF_LENGTH = 0.045
KETTLE_STANDOFF_Z = 0.035
"""The standoffs join the wall to the handle bar 0.035 m above and below the handle point."""
KETTLE_DENSITY = 500.0
KETTLE_RGBA = (0.75, 0.76, 0.78, 1.0)
KETTLE_LID_RGBA = (0.3, 0.3, 0.32, 1.0)
KETTLE_HANDLE_RGBA = (0.15, 0.15, 0.15, 1.0)


def add_kettle(
    scene: mujoco.MjSpec, name: str, pos: tuple[float, float, float], quat: tuple[float, ...]
) -> None:
    """A free kettle ``name`` (free joint ``{name}:joint``) with its frame at ``pos`` / ``quat`` (wxyz),
    0.1 m above its bottom: the cylinder ``{name}``, the handle ``{name}:handle`` on its local +x and the
    spout ``{name}:spout`` on −x, task points ``{name}:handle_point`` (the bar's centre) and
    ``{name}:spout_point`` (the spout's tip), sites with ``framepos`` sensors of the same names."""
    body = scene.worldbody.add_body(name=name, pos=list(pos), quat=list(quat))
    body.add_freejoint(name=f"{name}:joint")
    common = {"condim": 4, "contype": 1, "conaffinity": 1, "friction": FRICTION, "density": KETTLE_DENSITY}
    visual = {"contype": 0, "conaffinity": 0, "mass": 0.0, "rgba": list(KETTLE_LID_RGBA)}
    half = 0.5 * (KETTLE_TOP - KETTLE_BOTTOM)
    body.add_geom(
        name=name, type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[KETTLE_RADIUS, half, 0.0],
        pos=[0.0, 0.0, KETTLE_BOTTOM + half], rgba=list(KETTLE_RGBA), **common,
    )  # fmt: skip
    body.add_geom(
        name=f"{name}:lid", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[KETTLE_RADIUS - 0.008, 0.002, 0.0],
        pos=[0.0, 0.0, KETTLE_TOP], **visual,
    )  # fmt: skip
    body.add_geom(
        name=f"{name}:knob", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.012, 0.0, 0.0],
        pos=[0.0, 0.0, KETTLE_TOP + 0.008], **visual,
    )  # fmt: skip
    hx, _, hz = KETTLE_HANDLE_POINT
    body.add_geom(
        name=f"{name}:handle", type=mujoco.mjtGeom.mjGEOM_CAPSULE,
        size=[KETTLE_HANDLE_RADIUS, KETTLE_HANDLE_HALF_LENGTH, 0.0], pos=[hx, 0.0, hz],
        rgba=list(KETTLE_HANDLE_RGBA), **common,
    )  # fmt: skip
    stand = 0.5 * (hx - KETTLE_RADIUS)  # half the distance from the wall to the bar's axis
    for j, zsign in enumerate((1.0, -1.0)):
        body.add_geom(
            name=f"{name}:standoff{j}", type=BOX, size=[stand, 0.007, 0.007],
            pos=[KETTLE_RADIUS + stand, 0.0, hz + zsign * KETTLE_STANDOFF_Z], rgba=list(KETTLE_HANDLE_RGBA),
            **common,
        )  # fmt: skip
    for part, (start, end) in (
        ("spout_rise", (KETTLE_SPOUT_ROOT, KETTLE_SPOUT_BEND)),
        ("spout", (KETTLE_SPOUT_BEND, KETTLE_SPOUT_POINT)),
    ):
        body.add_geom(
            name=f"{name}:{part}", type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[KETTLE_SPOUT_RADIUS, 0.0, 0.0],
            fromto=[*start, *end], rgba=list(KETTLE_RGBA), **common,
        )  # fmt: skip
    for point, at in (("handle_point", KETTLE_HANDLE_POINT), ("spout_point", KETTLE_SPOUT_POINT)):
        body.add_site(name=f"{name}:{point}", pos=list(at), size=[0.005, 0.0, 0.0], group=3)
        add_point_sensor(scene, f"{name}:{point}")
