"""Task objects built from MJCF primitives: egg, pen, cube, ball, the pot (`sim.vessels`), their
visual-only goal markers, and the static table of the table tasks.

Sizes follow the OpenAI hand assets that Bi-DexHands loads (``egg.xml``: ellipsoid 0.03×0.03×0.04 m,
density 500; ``pen.xml``: capsule radius 0.008, half-length 0.1) and the gymnasium-robotics block
(0.05 m cube, density 567) for ShadowHand's ``cube_multicolor``; the fork's TwoCatchAbreast
throws balls (``create_sphere(0.03)``, density 250).

The table is Bi-DexHands' ``create_box(x, y, z)`` with ``fix_base_link``: one box geom on the world
body, its top at height ``z``, centred over a floor point (the origin unless a task moves it). It
collides with the objects and with the hands (the hands' collision geoms have ``contype 1``, the
table ``conaffinity 1``), so fingers push on it instead of passing through.

Goal markers are bodies with a free joint, ``gravcomp = 1`` and no collisions, so that their pose
is part of ``qpos`` (a stored ``qpos`` reproduces the frame with the goal in it) while they never
move or touch anything.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco

from sim.vessels import add_pot_geoms

OBJECT_KINDS = ("egg", "pen", "cube", "ball", "pot")

Quat = tuple[float, float, float, float]
IDENTITY: Quat = (1.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Shape:
    """Primitive geometry of an object kind."""

    type: mujoco.mjtGeom
    size: tuple[float, float, float]
    density: float
    rgba: tuple[float, float, float, float]


SHAPES: dict[str, Shape] = {
    "egg": Shape(mujoco.mjtGeom.mjGEOM_ELLIPSOID, (0.03, 0.03, 0.04), 500.0, (0.95, 0.85, 0.6, 1.0)),
    "pen": Shape(mujoco.mjtGeom.mjGEOM_CAPSULE, (0.008, 0.1, 0.0), 1000.0, (0.2, 0.45, 0.85, 1.0)),
    "cube": Shape(mujoco.mjtGeom.mjGEOM_BOX, (0.025, 0.025, 0.025), 567.0, (0.85, 0.3, 0.25, 1.0)),
    "ball": Shape(mujoco.mjtGeom.mjGEOM_SPHERE, (0.03, 0.0, 0.0), 250.0, (0.98, 0.6, 0.72, 1.0)),
}


def add_object(
    scene: mujoco.MjSpec, name: str, kind: str, pos: tuple[float, float, float], quat: Quat = IDENTITY
) -> None:
    """A free rigid object ``name`` (its free joint is ``{name}:joint``) at ``pos``, orientation ``quat``
    (wxyz)."""
    body = scene.worldbody.add_body(name=name, pos=list(pos), quat=list(quat))
    body.add_freejoint(name=f"{name}:joint")
    if kind == "pot":
        add_pot_geoms(body, name, collide=True)
        return
    shape = SHAPES[kind]
    body.add_geom(
        name=name, type=shape.type, size=list(shape.size), density=shape.density, rgba=list(shape.rgba),
        condim=4, contype=1, conaffinity=1, friction=[1.0, 0.005, 0.0001],
    )  # fmt: skip


def add_goal(
    scene: mujoco.MjSpec, name: str, kind: str, pos: tuple[float, float, float], quat: Quat = IDENTITY
) -> None:
    """A visual-only goal marker ``name`` shaped like ``kind`` (half transparent, never collides)."""
    body = scene.worldbody.add_body(name=name, pos=list(pos), quat=list(quat), gravcomp=1.0)
    body.add_freejoint(name=f"{name}:joint")
    if kind == "pot":
        add_pot_geoms(body, name, collide=False)
        return
    shape = SHAPES[kind]
    r, g, b, _ = shape.rgba
    body.add_geom(
        name=name, type=shape.type, size=list(shape.size), mass=0.01, rgba=[r, g, b, 0.35],
        contype=0, conaffinity=0, group=2,
    )  # fmt: skip


TABLE_RGBA = (0.55, 0.42, 0.3, 1.0)


def add_table(
    scene: mujoco.MjSpec,
    size: tuple[float, float, float],
    friction: float = 1.0,
    center: tuple[float, float] = (0.0, 0.0),
) -> None:
    """A static box table ``size = (x, y, z)`` metres (full extents), its top at ``z``, centred over
    ``center = (x, y)``."""
    x, y, z = size
    cx, cy = center
    scene.worldbody.add_geom(
        name="table", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.5 * x, 0.5 * y, 0.5 * z], pos=[cx, cy, 0.5 * z],
        rgba=list(TABLE_RGBA), condim=4, contype=1, conaffinity=1, friction=[friction, 0.005, 0.0001],
    )  # fmt: skip
