"""Articulated task objects built from MJCF primitives: Switch's hinged-button switch and the door
tasks' double door.

Bi-DexHands loads them from SAPIEN PartNet-Mobility URDFs (``mjcf/switch/102872``,
``mjcf/door``); here every part is boxes (and the door's capsule handle bars) on a body with one
hinge joint (range, damping, frictionloss), so every contact is primitive-primitive and the joint
angle is part of ``qpos`` (a stored ``qpos`` reproduces the frame). The static parts are geoms of a
body welded to the world, like the bucket of `sim.vessels`.

Each moving part carries a site at its task point (Bi-DexHands' "handle" point) and a ``framepos``
sensor of the same name on it (``{name}:point`` for a switch, ``{name}:point0/1`` for the door's
leaves), so the tasks read the point's world position from ``sensordata`` as they read the palm
points.

The switch (`add_switch`): a 0.10 × 0.08 × 0.10 m base box standing on the table, its frame at
the base's top centre, and a 0.07 m lever (``{name}:button``) on a hinge along +y at
(−0.035, 0, 0.0129) in that frame. At rest (angle 0) the lever's +x end is raised by
`SWITCH_RANGE` = 0.5585 rad; pressing it down turns the hinge to 0.5585, where the lever lies
level. The task point is the lever's end on its centre line, so its height is
``0.0129 + 0.07·sin(0.5585 − q)`` above the frame: 0.05 at rest, as Bi-DexHands' constant
``1.4 − (zR + zL) = 0`` wants for two switches whose frames are at z 0.65, and 0.0371 lower when
pressed to the limit. The button carries ``gravcomp`` (a real switch's spring or detent holds it;
without it the lever's weight would press it) and stays where it is pushed, as the URDF's
undriven joint does in Isaac.

The door (`add_door`): a fixed frame (two posts, two beams) and two 0.395 × 0.6 × 0.016 m leaves
hinged on vertical axes at y = ±0.4 of the frame, each turning 0..π/2, with a vertical handle bar
on two standoffs at its handle point, 0.39 m from the hinge and 0.04 m out from the leaf. The
Inward door is the same door turned π about y (`INWARD`), its handles moved to the face that then
looks at the hands.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

BOX = mujoco.mjtGeom.mjGEOM_BOX
FRICTION = [1.0, 0.005, 0.0001]

SWITCH_RANGE = 0.5585
"""The switch hinge's range 0..0.5585 rad (the URDF's revolute joint)."""
SWITCH_BASE_HALF = (0.05, 0.04, 0.05)
"""Half extents of the switch base box (m); its top is the switch frame."""
SWITCH_LEVER = 0.07
"""Lever length from the hinge to the task point (m)."""
SWITCH_LEVER_HALF = (0.5 * SWITCH_LEVER, 0.025, 0.006)
SWITCH_PIVOT = (-0.035, 0.0, 0.05 - SWITCH_LEVER * math.sin(SWITCH_RANGE))
"""The hinge's position in the switch frame: the task point is 0.05 m above the frame at rest."""
SWITCH_DAMPING = 0.02
"""Hinge damping (N·m·s/rad): the lever does not bounce off its limits."""
SWITCH_FRICTIONLOSS = 0.005
"""Hinge dry friction (N·m): about 0.07 N at the lever's end, far below a fingertip's push."""
SWITCH_ARMATURE = 0.01
"""Hinge armature (kg·m²). MuJoCo's soft limit yields in proportion to the joint's inertia: on the bare
21 g lever a hand's push (≤ 83 N) sank it 0.1 rad past its limit; with this armature, < 0.01 rad."""
LIMIT_SOLIMP = (0.95, 0.99, 0.001, 0.5, 2.0)
"""Joint-limit impedance of the articulated hinges (MuJoCo's default 0.9, 0.95, 0.001, 0.5, 2): a harder stop."""
SWITCH_BASE_RGBA = (0.85, 0.85, 0.8, 1.0)
SWITCH_BUTTON_RGBA = (0.8, 0.25, 0.2, 1.0)


def switch_point_height(q: np.ndarray) -> np.ndarray:
    """Height of the switch's task point above its frame at hinge angle ``q`` (rad)."""
    return SWITCH_PIVOT[2] + SWITCH_LEVER * np.sin(SWITCH_RANGE - np.asarray(q))


def add_point_sensor(scene: mujoco.MjSpec, name: str) -> None:
    """A ``framepos`` sensor ``name`` on the site ``name`` (the object's task point)."""
    scene.add_sensor(
        name=name, type=mujoco.mjtSensor.mjSENS_FRAMEPOS, objtype=mujoco.mjtObj.mjOBJ_SITE, objname=name
    )


def add_switch(scene: mujoco.MjSpec, name: str, pos: tuple[float, float, float]) -> None:
    """A switch with its frame (the base's top centre) at ``pos``: base body ``name`` welded to the
    world, button body ``{name}:button`` on the hinge ``{name}:hinge``, task point ``{name}:point``."""
    body = scene.worldbody.add_body(name=name, pos=list(pos))
    bx, by, bz = SWITCH_BASE_HALF
    common = {"condim": 4, "contype": 1, "conaffinity": 1, "friction": FRICTION}
    body.add_geom(
        name=f"{name}:base", type=BOX, size=[bx, by, bz], pos=[0.0, 0.0, -bz], rgba=list(SWITCH_BASE_RGBA),
        **common,
    )  # fmt: skip
    px, _, pz = SWITCH_PIVOT
    # the lever's bearing block, from the base's top up to the hinge: visual only, since MuJoCo does
    # not filter contacts between a child and a parent welded to the world, and the hinge holds the lever
    body.add_geom(
        name=f"{name}:bearing", type=BOX, size=[0.006, 0.03, 0.5 * pz], pos=[px, 0.0, 0.5 * pz],
        rgba=list(SWITCH_BASE_RGBA), contype=0, conaffinity=0,
    )  # fmt: skip
    # joint ranges are in degrees: the scene spec keeps MJCF's default angle unit
    tilt = -SWITCH_RANGE  # at rest the lever's +x end is raised by the whole range
    button = body.add_body(
        name=f"{name}:button", pos=[px, 0.0, pz], quat=[math.cos(0.5 * tilt), 0.0, math.sin(0.5 * tilt), 0.0],
        gravcomp=1.0,
    )  # fmt: skip
    button.add_joint(
        name=f"{name}:hinge", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0.0, 1.0, 0.0], range=[0.0, math.degrees(SWITCH_RANGE)],
        limited=mujoco.mjtLimited.mjLIMITED_TRUE, damping=SWITCH_DAMPING, frictionloss=SWITCH_FRICTIONLOSS,
        armature=SWITCH_ARMATURE, solimp_limit=list(LIMIT_SOLIMP),
    )  # fmt: skip
    lx, ly, lz = SWITCH_LEVER_HALF
    button.add_geom(
        name=f"{name}:lever", type=BOX, size=[lx, ly, lz], pos=[lx, 0.0, 0.0], rgba=list(SWITCH_BUTTON_RGBA),
        density=500.0, **common,
    )  # fmt: skip
    button.add_site(name=f"{name}:point", pos=[SWITCH_LEVER, 0.0, 0.0], size=[0.005, 0.0, 0.0], group=3)
    add_point_sensor(scene, f"{name}:point")


DOOR_HINGE_Y = 0.4
"""The two leaves' hinge lines are at y = ±0.4 m in the door frame."""
DOOR_LEAF_HALF = (0.008, 0.1975, 0.3)
"""Half extents of a leaf (m): 0.016 thick, 0.395 wide (its free edge 5 mm from the centre), 0.6 tall."""
DOOR_HANDLE_OFFSET = (0.04, 0.39)
"""The handle point in a leaf's frame (the hinge): 0.04 m out from the leaf's centre plane on the hands'
side, 0.39 m from the hinge towards the centre (Bi-DexHands' offsets)."""
DOOR_HANDLE_RADIUS = 0.008
DOOR_HANDLE_HALF_LENGTH = 0.1
DOOR_RANGE = 0.5 * math.pi
"""Each leaf turns 0..π/2 (the URDF's revolute joints)."""
DOOR_DAMPING = 0.5
"""Leaf hinge damping (N·m·s/rad): a pushed leaf coasts to a stop within ~0.2 rad instead of swinging on."""
DOOR_FRICTIONLOSS = 0.2
"""Leaf hinge dry friction (N·m): 0.5 N at the handle; the leaves hold still at zero action."""
DOOR_ARMATURE = 0.01
DOOR_RGBA = (0.55, 0.4, 0.28, 1.0)
DOOR_FRAME_RGBA = (0.35, 0.3, 0.28, 1.0)
DOOR_HANDLE_RGBA = (0.8, 0.75, 0.3, 1.0)

INWARD = (0.0, 0.0, 1.0, 0.0)
"""The door frame's orientation for the Inward tasks: π about y (Bi-DexHands' euler (0, π, 0))."""
OUTWARD = (1.0, 0.0, 0.0, 0.0)


def add_door(scene: mujoco.MjSpec, name: str, pos: tuple[float, float, float], inward: bool) -> None:
    """A double door: a frame ``name`` welded to the world at ``pos`` and two leaves ``{name}:leaf0``
    (hinge at +y, its handle point ``{name}:point0``) and ``{name}:leaf1`` (−y), hinges
    ``{name}:hinge0/1`` 0..π/2.

    In the door frame a positive angle swings each leaf's free edge towards −x, and the handles stand
    out 0.04 m on the +x face (outward door, identity orientation: the leaves open away from hands on
    the +x side). ``inward`` turns the frame π about y and puts the handles on its −x face, so that
    they face the +x side in the world and the leaves open towards it. The frame's posts and beams
    leave ≥ 3 mm to the leaves at every angle: MuJoCo does not filter contacts between a leaf and its
    parent welded to the world.
    """
    body = scene.worldbody.add_body(name=name, pos=list(pos), quat=list(INWARD if inward else OUTWARD))
    common = {"condim": 4, "contype": 1, "conaffinity": 1, "friction": FRICTION}
    t, hw, hh = DOOR_LEAF_HALF
    post_y = DOOR_HINGE_Y + 0.012 + 0.01  # inner face 12 mm outside the hinge line
    for k, sign in enumerate((1.0, -1.0)):
        body.add_geom(
            name=f"{name}:post{k}", type=BOX, size=[0.02, 0.01, hh + 0.032], pos=[0.0, sign * post_y, 0.0],
            rgba=list(DOOR_FRAME_RGBA), **common,
        )  # fmt: skip
        body.add_geom(
            name=f"{name}:beam{k}", type=BOX, size=[0.02, post_y + 0.01, 0.01], pos=[0.0, 0.0, sign * (hh + 0.022)],
            rgba=list(DOOR_FRAME_RGBA), **common,
        )  # fmt: skip
    side = -1.0 if inward else 1.0  # the handles' face in the door frame
    out, along = DOOR_HANDLE_OFFSET
    for k, sign in enumerate((1.0, -1.0)):  # leaf 0 hinged at +y, leaf 1 at −y
        leaf = body.add_body(name=f"{name}:leaf{k}", pos=[0.0, sign * DOOR_HINGE_Y, 0.0])
        leaf.add_joint(
            name=f"{name}:hinge{k}", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0.0, 0.0, -sign],
            range=[0.0, math.degrees(DOOR_RANGE)], limited=mujoco.mjtLimited.mjLIMITED_TRUE,
            damping=DOOR_DAMPING, frictionloss=DOOR_FRICTIONLOSS, armature=DOOR_ARMATURE,
            solimp_limit=list(LIMIT_SOLIMP),
        )  # fmt: skip
        leaf.add_geom(
            name=f"{name}:leaf{k}", type=BOX, size=[t, hw, hh], pos=[0.0, -sign * (0.005 + hw), 0.0],
            rgba=list(DOOR_RGBA), density=500.0, **common,
        )  # fmt: skip
        point = [side * out, -sign * along, 0.0]
        leaf.add_geom(
            name=f"{name}:handle{k}", type=mujoco.mjtGeom.mjGEOM_CAPSULE,
            size=[DOOR_HANDLE_RADIUS, DOOR_HANDLE_HALF_LENGTH, 0.0], pos=point, rgba=list(DOOR_HANDLE_RGBA),
            density=500.0, **common,
        )  # fmt: skip
        stand = 0.5 * (out - t)  # from the leaf's face to the bar's axis
        for j, zsign in enumerate((1.0, -1.0)):
            leaf.add_geom(
                name=f"{name}:standoff{k}{j}", type=BOX, size=[stand, 0.006, 0.006],
                pos=[side * (t + stand), -sign * along, zsign * (DOOR_HANDLE_HALF_LENGTH - 0.01)],
                rgba=list(DOOR_HANDLE_RGBA), density=500.0, **common,
            )  # fmt: skip
        leaf.add_site(name=f"{name}:point{k}", pos=point, size=[0.005, 0.0, 0.0], group=3)
        add_point_sensor(scene, f"{name}:point{k}")
