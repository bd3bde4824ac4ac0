"""Articulated task objects built from MJCF primitives: Switch's hinged-button switch and the door
tasks' double door (welded to the world), and the loose ones, Pen's pen with its sliding cap and
Scissors' scissors with a hinged blade (`add_pen`, `add_scissors`: a free root body and one jointed
child, both lying on the table), and BottleCap's bottle with a screw cap (`add_bottle`: a free root
body and a cap on a slide and a hinge tied by a thread equality, held in a hand).

Bi-DexHands loads them from SAPIEN PartNet-Mobility URDFs (``mjcf/switch/102872``,
``mjcf/door``, ``mjcf/pen``, ``mjcf/scissors/10495``); here every part is boxes (capsules for the
door's handle bars and the pen) on a body with one hinge or slide joint (range, damping,
frictionloss), so every contact is primitive-primitive and the joint position is part of ``qpos``
(a stored ``qpos`` reproduces the frame). The static parts are geoms of a body welded to the world,
like the bucket of `sim.vessels`.

Each moving part carries a site at its task point (Bi-DexHands' "handle" point) and a ``framepos``
sensor of the same name on it (``{name}:point`` for a switch, ``{name}:point0/1`` for the door's
leaves, the pen and the scissors), so the tasks read the point's world position from ``sensordata`` as they read the palm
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

The bottle (`add_bottle`): a 0.06 m wide, 0.16 m long body cylinder centred on the bottle frame, a
neck, and a 0.044 m wide, 0.04 m tall cap centred 0.15 m up the axis. The cap body carries a slide
(0..0.064 m up the axis) and a continuous hinge (about it), and a joint equality ``slide = 0.02·hinge``
is the thread: the cap rises only as it is turned counter-clockwise seen from above. The cap's frame
is the bottle's when closed, so its origin (``{name}:cap_up``) minus the bottle's root is the lift.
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


# --------------------------------------------------------------------- free-floating articulated objects
# Pen and Scissors lie loose on the table: their root body has a free joint (its pose is in ``qpos``
# like a free object's) and one child part on a limited joint.

PEN_RADIUS = 0.015
"""Radius of the pen's barrel and cap capsules (m). One radius for both: a wider cap would hold the
barrel off the table, the pen resting on the cap alone with its centre of mass near the cap's end."""
PEN_BARREL = (-0.02, 0.12)
"""The barrel's capsule segment along the pen's local y (m), from its tip to its back end."""
PEN_CAP = (-0.14, -0.01)
"""The cap's capsule segment along the pen's local y (m) with the cap closed (slide at 0): it covers
the barrel's tip by 0.01 m (parent and child: MuJoCo filters their contacts)."""
PEN_BODY_POINT = 0.07
"""Hand 1's task point on the barrel: the pen frame + 0.07 m along its y (Bi-DexHands' offset)."""
PEN_CAP_POINT = -0.1
"""Hand 0's task point: the cap frame − 0.1 m along y (Bi-DexHands' offset)."""
PEN_CAP_FRAME = 0.01
"""The cap frame on the pen's y axis with the cap closed: it puts the two task points 0.16 m apart
at rest, where Bi-DexHands' pull term ``5·‖hR − hL‖ − 0.8`` is 0."""
PEN_RANGE = 0.492
"""The cap slides 0..0.492 m along the pen's −y (the URDF's prismatic joint)."""
PEN_DENSITY = 500.0
"""The fork's ``object_asset_options.density``: barrel 0.057 kg, cap 0.053 kg."""
PEN_SLIDE_DAMPING = 1.0
"""Cap slide damping (N·s/m): a tugged cap stops within millimetres once let go."""
PEN_SLIDE_FRICTIONLOSS = 0.5
"""Cap slide dry friction (N): the cap stays on when the pen is knocked about, and comes off under a
pull far below a hand's base force (≤ 83 N)."""
PEN_TABLE_FRICTION = 0.3
"""Sliding friction between the pen's capsules and the table or floor (plastic on wood; the fingers'
contacts keep MuJoCo's larger-of-the-pair 1). With one friction for both, fingers pressing down on
the lying pen press it onto the table as hard, so no press could drag the cap: the table's grip on
the cap grows with the press exactly as the fingers' does."""
PEN_RGBA = (0.15, 0.3, 0.75, 1.0)
PEN_CAP_RGBA = (0.9, 0.85, 0.2, 1.0)


def _capsule_along_y(
    body: mujoco.MjsBody, name: str, radius: float, ends: tuple[float, float], rgba: tuple[float, ...],
    density: float,
) -> None:  # fmt: skip
    body.add_geom(
        name=name, type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[radius, 0.0, 0.0],
        fromto=[0.0, ends[0], 0.0, 0.0, ends[1], 0.0], rgba=list(rgba), density=density, condim=4,
        contype=1, conaffinity=1, friction=FRICTION,
    )  # fmt: skip


def add_pen(
    scene: mujoco.MjSpec, name: str, pos: tuple[float, float, float], quat: tuple[float, ...]
) -> None:
    """A free pen ``name`` (free joint ``{name}:joint``) at ``pos`` / ``quat`` (wxyz), lying along its
    local y: a barrel capsule (`PEN_BARREL`) and a cap ``{name}:cap`` on the slide ``{name}:slide``
    (0..`PEN_RANGE` along −y) over its tip. Task points: ``{name}:point0`` on the cap,
    ``{name}:point1`` on the barrel (sensors of the same names)."""
    body = scene.worldbody.add_body(name=name, pos=list(pos), quat=list(quat))
    body.add_freejoint(name=f"{name}:joint")
    _capsule_along_y(body, f"{name}:barrel", PEN_RADIUS, PEN_BARREL, PEN_RGBA, PEN_DENSITY)
    body.add_site(name=f"{name}:point1", pos=[0.0, PEN_BODY_POINT, 0.0], size=[0.005, 0.0, 0.0], group=3)
    cap = body.add_body(name=f"{name}:cap", pos=[0.0, PEN_CAP_FRAME, 0.0])
    cap.add_joint(
        name=f"{name}:slide", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0.0, -1.0, 0.0], range=[0.0, PEN_RANGE],
        limited=mujoco.mjtLimited.mjLIMITED_TRUE, damping=PEN_SLIDE_DAMPING,
        frictionloss=PEN_SLIDE_FRICTIONLOSS, solimp_limit=list(LIMIT_SOLIMP),
    )  # fmt: skip
    lo, hi = PEN_CAP
    _capsule_along_y(
        cap, f"{name}:cap", PEN_RADIUS, (lo - PEN_CAP_FRAME, hi - PEN_CAP_FRAME), PEN_CAP_RGBA, PEN_DENSITY
    )
    cap.add_site(name=f"{name}:point0", pos=[0.0, PEN_CAP_POINT, 0.0], size=[0.005, 0.0, 0.0], group=3)
    add_point_sensor(scene, f"{name}:point0")
    add_point_sensor(scene, f"{name}:point1")
    # the pen's contacts with the world body's geoms (table, floor) are explicit pairs with the
    # table friction; the automatic ones are excluded so that each such contact exists once
    for part in (name, f"{name}:cap"):
        scene.add_exclude(bodyname1="world", bodyname2=part)
    for geom in (f"{name}:barrel", f"{name}:cap"):
        for world_geom in ("table", "floor"):
            scene.add_pair(
                geomname1=geom, geomname2=world_geom, condim=4,
                friction=[PEN_TABLE_FRICTION, PEN_TABLE_FRICTION, 0.005, 0.0001, 0.0001],
            )  # fmt: skip


def pen_point_distance(q: np.ndarray) -> np.ndarray:
    """``‖hR − hL‖`` of the pen's two task points with the cap slid ``q`` m out (0.16 + q)."""
    return PEN_BODY_POINT - (PEN_CAP_FRAME + PEN_CAP_POINT) + np.asarray(q)


SCISSORS_RANGE = (-0.597, 0.4)
"""The hinge's range (rad), the URDF's revolute ``joint_0``; the blades are closed at −0.597 and
``q + 0.597`` is the angle between them."""
SCISSORS_START = -0.59
"""The hinge angle at reset (the fork's): the blades 0.007 rad apart, closed."""
SCISSORS_HALF_T = 0.004
"""Half the thickness of a blade and an arm (m); the second blade lies on top of the first."""
SCISSORS_BLADE_HALF = (0.08, 0.012)
"""Half length and half width of a blade (m): 0.16 m from the pivot along −x."""
SCISSORS_RING_CENTRE = (0.14, 0.05)
"""The first ring's centre in the scissors frame (m), the second's mirrored in y; the task points."""
SCISSORS_RING_HALF = 0.04
"""Half the outer width of a square ring (m): a 0.06 m hole inside 0.01 m bars, wide enough for two
or three of the Shadow Hand's ~0.02 m fingers to poke into."""
SCISSORS_RING_BAR = 0.005
SCISSORS_RING_HALF_HEIGHT = 0.008
"""Rings are 0.016 m tall (the blades 0.008 m), an edge for the fingers to hook; both stand on the table."""
SCISSORS_DENSITY = 1000.0
"""0.084 kg per half."""
SCISSORS_DAMPING = 0.01
"""Hinge damping (N·m·s/rad)."""
SCISSORS_FRICTIONLOSS = 0.005
"""Hinge dry friction (N·m): 0.04 N at a ring, so the blades stay as they are left at zero action."""
SCISSORS_ARMATURE = 0.001
SCISSORS_RGBA = (0.75, 0.76, 0.8, 1.0)
SCISSORS_HANDLE_RGBA = ((0.85, 0.25, 0.2, 1.0), (0.2, 0.35, 0.8, 1.0))


def _scissors_half(
    body: mujoco.MjsBody, name: str, side: float, blade_z: float, rgba: tuple[float, float, float, float]
) -> None:
    """One half on ``body``: a blade along −x at height ``blade_z``, an arm from the pivot to the
    ring on the ``side`` (±1) of y, and the square ring standing on the table (its bars' bottoms at
    the frame's −`SCISSORS_HALF_T`)."""
    common = {"condim": 4, "contype": 1, "conaffinity": 1, "friction": FRICTION, "density": SCISSORS_DENSITY}
    t = SCISSORS_HALF_T
    bl, bw = SCISSORS_BLADE_HALF
    body.add_geom(
        name=f"{name}:blade", type=BOX, size=[bl, bw, t], pos=[-bl, 0.0, blade_z], rgba=list(SCISSORS_RGBA),
        **common,
    )  # fmt: skip
    cx, cy = SCISSORS_RING_CENTRE
    r, bar = SCISSORS_RING_HALF, SCISSORS_RING_BAR
    # the arm: from the pivot to the ring's inner corner nearest to it
    ex, ey = cx - r + bar, side * (cy - r + bar)
    length, angle = math.hypot(ex, ey), math.atan2(ey, ex)
    body.add_geom(
        name=f"{name}:arm", type=BOX, size=[0.5 * length, 0.005, t], pos=[0.5 * ex, 0.5 * ey, blade_z],
        quat=[math.cos(0.5 * angle), 0.0, 0.0, math.sin(0.5 * angle)], rgba=list(rgba), **common,
    )  # fmt: skip
    hz = SCISSORS_RING_HALF_HEIGHT
    z = hz - t
    bars = {
        "near": ((bar, r, hz), (cx - r + bar, side * cy)),
        "far": ((bar, r, hz), (cx + r - bar, side * cy)),
        "in": ((r - 2 * bar, bar, hz), (cx, side * (cy - r + bar))),
        "out": ((r - 2 * bar, bar, hz), (cx, side * (cy + r - bar))),
    }
    for part, (size, (x, y)) in bars.items():
        body.add_geom(
            name=f"{name}:ring_{part}", type=BOX, size=list(size), pos=[x, y, z], rgba=list(rgba), **common
        )


def add_scissors(
    scene: mujoco.MjSpec, name: str, pos: tuple[float, float, float], quat: tuple[float, ...]
) -> None:
    """Free scissors ``name`` (free joint ``{name}:joint``) lying flat with their frame (the pivot, at
    the lower blade's mid-height) at ``pos`` / ``quat``: the lower half on the root body, its ring on
    +y (task point ``{name}:point0``), and the upper half ``{name}:blade1`` on the vertical hinge
    ``{name}:hinge``, its ring on −y (``{name}:point1``). The blades point along −x, the rings along
    +x. Opening (``q`` up from −0.597) swings the upper half clockwise seen from above: its ring
    towards −y, its blade towards +y."""
    body = scene.worldbody.add_body(name=name, pos=list(pos), quat=list(quat))
    body.add_freejoint(name=f"{name}:joint")
    _scissors_half(body, f"{name}:half0", 1.0, 0.0, SCISSORS_HANDLE_RGBA[0])
    cx, cy = SCISSORS_RING_CENTRE
    ring_z = SCISSORS_RING_HALF_HEIGHT - SCISSORS_HALF_T
    body.add_site(name=f"{name}:point0", pos=[cx, cy, ring_z], size=[0.005, 0.0, 0.0], group=3)
    # the upper half's frame is turned so that the hinge's lower limit is the closed pose
    lo, hi = SCISSORS_RANGE
    blade = body.add_body(name=f"{name}:blade1", quat=[math.cos(0.5 * lo), 0.0, 0.0, math.sin(0.5 * lo)])
    blade.add_joint(
        name=f"{name}:hinge", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0.0, 0.0, -1.0],
        range=[math.degrees(lo), math.degrees(hi)], limited=mujoco.mjtLimited.mjLIMITED_TRUE,
        damping=SCISSORS_DAMPING, frictionloss=SCISSORS_FRICTIONLOSS, armature=SCISSORS_ARMATURE,
        solimp_limit=list(LIMIT_SOLIMP),
    )  # fmt: skip
    _scissors_half(blade, f"{name}:half1", -1.0, 2.0 * SCISSORS_HALF_T, SCISSORS_HANDLE_RGBA[1])
    blade.add_site(name=f"{name}:point1", pos=[cx, -cy, ring_z], size=[0.005, 0.0, 0.0], group=3)
    add_point_sensor(scene, f"{name}:point0")
    add_point_sensor(scene, f"{name}:point1")


def scissors_point1(q: np.ndarray) -> np.ndarray:
    """The upper ring's task point (x, y) in the scissors frame at hinge angle ``q``: the closed
    ring's centre turned clockwise by ``q + 0.597``."""
    theta = np.asarray(q) - SCISSORS_RANGE[0]
    cx, cy = SCISSORS_RING_CENTRE
    c, s = np.cos(theta), np.sin(theta)
    return np.stack([c * cx - s * cy, -s * cx - c * cy], axis=-1)


# --------------------------------------------------------------------- the bottle with a screw cap
# BottleCap's bottle is loose too (a free root body) and is held in hand 1's palm; its cap turns on a
# hinge about the bottle's axis and rises on a slide along it, the two tied by a thread (an equality).

BOTTLE_RADIUS = 0.03
"""Radius of the bottle's body cylinder (m): a 0.06 m bottle, which the Shadow Hand's fingers wrap."""
BOTTLE_HALF_HEIGHT = 0.08
"""Half the height of the body cylinder (m), centred on the bottle frame."""
BOTTLE_NECK = (0.015, 0.08, 0.13)
"""The neck cylinder: radius, and its ends along the bottle's z (m)."""
BOTTLE_CAP_POINT = 0.15
"""The cap's task point on the bottle's axis: the bottle frame + 0.15 m along z (Bi-DexHands' offset),
the closed cap's centre."""
BOTTLE_CAP_RADIUS = 0.022
BOTTLE_CAP_HALF_HEIGHT = 0.02
"""The cap cylinder: radius 0.022 m, 0.04 m tall, its centre at `BOTTLE_CAP_POINT` closed."""
BOTTLE_RANGE = 0.064
"""The cap rises 0..0.064 m along the bottle's axis (the URDF's prismatic ``link_0_helper``)."""
BOTTLE_THREAD = 0.02
"""The thread: the cap rises 0.02 m per radian it is turned counter-clockwise seen from above (an
equality ``slide = 0.02·hinge``), so it reaches the slide's end (0.064 m) after 3.2 rad."""
BOTTLE_THREAD_SOLIMP = (0.99, 0.999, 0.001, 0.5, 2.0)
"""The thread equality's impedance (MuJoCo's default 0.9, 0.95, ...): with the default, a 0.2 N pull
on the 18 g cap of an upright bottle slid it 0.04 m with the hinge turned 0.09 rad (the thread violated by 0.039 m); with
this one by 0.001 m."""
BOTTLE_HINGE_FRICTIONLOSS = 0.005
"""Cap hinge dry friction (N·m): 0.23 N at the cap's rim; a lifted cap stays where it was turned (its
weight along the tilted axis, 0.14 N, gives 0.003 N·m through the thread)."""
BOTTLE_HINGE_DAMPING = 0.002
"""Cap hinge damping (N·m·s/rad), small beside the dry friction: at 1.5 rad/s it resists with 0.003 N·m."""
BOTTLE_HINGE_ARMATURE = 0.0001
"""Cap hinge armature (kg·m²), 20 times the cap's own 4.4e-6 about its axis (MuJoCo's soft limits and
equalities yield in proportion to a joint's inertia, see `SWITCH_ARMATURE`)."""
BOTTLE_DENSITY = 300.0
"""Density of the solid cylinders (kg/m³): bottle 0.15 kg, cap 0.018 kg, about an empty plastic bottle."""
BOTTLE_RGBA = (0.3, 0.65, 0.5, 0.9)
BOTTLE_CAP_RGBA = (0.85, 0.2, 0.2, 1.0)


def _cylinder(
    body: mujoco.MjsBody, name: str, radius: float, ends: tuple[float, float], rgba: tuple[float, ...],
    density: float,
) -> None:  # fmt: skip
    body.add_geom(
        name=name, type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[radius, 0.5 * (ends[1] - ends[0]), 0.0],
        pos=[0.0, 0.0, 0.5 * (ends[0] + ends[1])], rgba=list(rgba), density=density, condim=4,
        contype=1, conaffinity=1, friction=FRICTION,
    )  # fmt: skip


def add_bottle(
    scene: mujoco.MjSpec, name: str, pos: tuple[float, float, float], quat: tuple[float, ...]
) -> None:
    """A free bottle ``name`` (free joint ``{name}:joint``) at ``pos`` / ``quat`` (wxyz), its axis along
    its local z: a body cylinder centred on the frame, a neck, and the cap ``{name}:cap`` on the slide
    ``{name}:slide`` (0..`BOTTLE_RANGE` up the axis) and the continuous hinge ``{name}:hinge`` (about
    the axis), coupled by the thread equality ``{name}:thread`` (`BOTTLE_THREAD`).

    The cap body's frame coincides with the bottle's when the cap is closed, so the cap's frame origin
    (Bi-DexHands' "cap up" point, the cap link's position) is the bottle's root + slide along the axis.
    Sites and sensors: ``{name}:cap_point`` (the bottle frame + `BOTTLE_CAP_POINT` along z, fixed to
    the bottle) and ``{name}:cap_up`` (the cap frame's origin)."""
    body = scene.worldbody.add_body(name=name, pos=list(pos), quat=list(quat))
    body.add_freejoint(name=f"{name}:joint")
    h = BOTTLE_HALF_HEIGHT
    _cylinder(body, f"{name}:body", BOTTLE_RADIUS, (-h, h), BOTTLE_RGBA, BOTTLE_DENSITY)
    r, lo, hi = BOTTLE_NECK
    _cylinder(body, f"{name}:neck", r, (lo, hi), BOTTLE_RGBA, BOTTLE_DENSITY)
    body.add_site(name=f"{name}:cap_point", pos=[0.0, 0.0, BOTTLE_CAP_POINT], size=[0.005, 0.0, 0.0], group=3)
    cap = body.add_body(name=f"{name}:cap")
    cap.add_joint(
        name=f"{name}:slide", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0.0, 0.0, 1.0], range=[0.0, BOTTLE_RANGE],
        limited=mujoco.mjtLimited.mjLIMITED_TRUE, solimp_limit=list(LIMIT_SOLIMP),
    )  # fmt: skip
    cap.add_joint(
        name=f"{name}:hinge", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0.0, 0.0, 1.0],
        limited=mujoco.mjtLimited.mjLIMITED_FALSE, damping=BOTTLE_HINGE_DAMPING,
        frictionloss=BOTTLE_HINGE_FRICTIONLOSS, armature=BOTTLE_HINGE_ARMATURE,
    )  # fmt: skip
    c, ch = BOTTLE_CAP_POINT, BOTTLE_CAP_HALF_HEIGHT
    _cylinder(cap, f"{name}:cap", BOTTLE_CAP_RADIUS, (c - ch, c + ch), BOTTLE_CAP_RGBA, BOTTLE_DENSITY)
    cap.add_site(name=f"{name}:cap_up", pos=[0.0, 0.0, 0.0], size=[0.005, 0.0, 0.0], group=3)
    scene.add_equality(
        name=f"{name}:thread", type=mujoco.mjtEq.mjEQ_JOINT, name1=f"{name}:slide", name2=f"{name}:hinge",
        data=[0.0, BOTTLE_THREAD] + [0.0] * 10, objtype=mujoco.mjtObj.mjOBJ_JOINT,
        solimp=list(BOTTLE_THREAD_SOLIMP),
    )  # fmt: skip
    add_point_sensor(scene, f"{name}:cap_point")
    add_point_sensor(scene, f"{name}:cap_up")
