"""The OpenAI Shadow Hand from the installed `gymnasium-robotics` wheel, and scene composition.

The MJCF is read from the installed package at run time (never copied into this repository) and
each hand is attached to the scene with `mujoco.MjSpec` attach under a name prefix (``R/`` for
hand 0, ``L/`` for hand 1). Both are right hands, as in Bi-DexHands.

Changes to the packaged hand, all to match Bi-DexHands' loading of the same file:
- only the four ``T_*J1c`` coupling tendons are kept (Bi-DexHands' ``shared.xml`` comments the
  other 40 tendon-limit tendons out; the joint ranges already bound those joints);
- the packaged joint sensors are removed; `add_hand_sensors` adds the ones the observations use;
- every hand body gets ``gravcomp = 1`` (Bi-DexHands loads the hand with ``disable_gravity``);
- the packaged hand geoms have ``conaffinity 0``, so the two hands never touch each other (in
  Isaac they could); objects collide with both hands and with the floor.

Free-base hands (every task but ShadowHand and HandOver) sit on a world-aligned base body with
3 slide and 3 hinge joints driven by position actuators (a deliberate deviation: Bi-DexHands pushes
the forearm with forces and torques; see `HandPlacement`).
"""

from __future__ import annotations

import importlib.util
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from sim.rotations import quat_from_euler_zyx, quat_mul, quat_rotate

FINGER_ACTUATORS: tuple[str, ...] = (
    "A_WRJ1", "A_WRJ0",
    "A_FFJ3", "A_FFJ2", "A_FFJ1",
    "A_MFJ3", "A_MFJ2", "A_MFJ1",
    "A_RFJ3", "A_RFJ2", "A_RFJ1",
    "A_LFJ4", "A_LFJ3", "A_LFJ2", "A_LFJ1",
    "A_THJ4", "A_THJ3", "A_THJ2", "A_THJ1", "A_THJ0",
)  # fmt: skip
"""The 20 finger actuators of one hand, in the order of the actions (Bi-DexHands' order)."""

HAND_JOINTS: tuple[str, ...] = (
    "WRJ1", "WRJ0",
    "FFJ3", "FFJ2", "FFJ1", "FFJ0",
    "MFJ3", "MFJ2", "MFJ1", "MFJ0",
    "RFJ3", "RFJ2", "RFJ1", "RFJ0",
    "LFJ4", "LFJ3", "LFJ2", "LFJ1", "LFJ0",
    "THJ4", "THJ3", "THJ2", "THJ1", "THJ0",
)  # fmt: skip
"""The 24 joints of one hand, in the order of `joint_pos` and of the observations."""

FINGERTIP_BODIES: tuple[str, ...] = ("ffdistal", "mfdistal", "rfdistal", "lfdistal", "thdistal")
FINGERTIP_SITES: tuple[str, ...] = ("S_fftip", "S_mftip", "S_rftip", "S_lftip", "S_thtip")

MOUNT_EULER_XYZ = (1.5708, 0.0, 3.14159)
"""Orientation of ``robot0:hand mount`` in the packaged ``robot.xml``; kept so that an identity task
pose gives Bi-DexHands' palm-up hand with the fingers along −y."""

HAND_PIVOT = np.array([0.0, 0.01, 0.29])
"""Point in the mount frame (near the hand's centre of mass) about which a free base rotates."""

PALM_POINT = (0.0, -0.02, 0.08)
"""Bi-DexHands' ``hand_pos``: palm body + 0.08 along local z − 0.02 along local y."""

CONTROL_DT = 1.0 / 60.0
PHYSICS_DT = 1.0 / 120.0
SUBSTEPS = 2


def hand_asset_dir() -> Path:
    """Directory of the packaged hand MJCF (found without importing `gymnasium_robotics`)."""
    spec = importlib.util.find_spec("gymnasium_robotics")
    if spec is None or not spec.submodule_search_locations:
        raise RuntimeError("gymnasium-robotics is not installed; it ships the Shadow Hand model")
    return Path(next(iter(spec.submodule_search_locations))) / "envs" / "assets" / "hand"


@dataclass(frozen=True)
class HandPlacement:
    """Where one hand sits and how its base moves.

    ``pos`` and ``euler_zyx`` are Bi-DexHands' hand start pose (``Quat.from_euler_zyx(rx, ry, rz)``).
    A free base maps base actions ``a[0:3]``, ``a[3:6]`` in [-1, 1] to position targets
    ``a·base_pos_range`` metres (world axes) and ``a·base_rot_range`` radians (hinges about world
    x, y, z through the hand pivot), tracked by position actuators whose force and torque limits
    are Bi-DexHands' maxima ``dt·transition_scale·1e5`` N and ``dt·orientation_scale·1e3`` N·m.
    """

    prefix: str
    pos: tuple[float, float, float]
    euler_zyx: tuple[float, float, float] = (0.0, 0.0, 0.0)
    free_base: bool = False
    base_pos_range: float = 0.1
    base_rot_range: float = 0.5
    base_force: float = 83.3
    base_torque: float = 8.33
    base_kp: float = 2000.0
    base_kp_rot: float = 100.0

    @property
    def mount_quat(self) -> np.ndarray:
        """World orientation (wxyz) of the hand mount at the start pose."""
        q_mount = np.zeros(4)
        mujoco.mju_euler2Quat(q_mount, np.array(MOUNT_EULER_XYZ), "xyz")
        return quat_mul(quat_from_euler_zyx(*self.euler_zyx), q_mount)


def new_scene() -> mujoco.MjSpec:
    """An empty scene with DexPrefs' timing: dt 1/120 s, implicitfast, 2 substeps per 60 Hz step."""
    scene = mujoco.MjSpec()
    scene.modelname = "dexprefs"
    scene.option.timestep = PHYSICS_DT
    scene.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    scene.option.iterations = 20
    scene.stat.center = [0.0, -0.5, 0.5]
    scene.stat.extent = 1.0
    scene.visual.global_.offwidth = 1280
    scene.visual.global_.offheight = 720
    scene.add_texture(
        name="floor_tex", type=mujoco.mjtTexture.mjTEXTURE_2D, builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        rgb1=[0.2, 0.3, 0.4], rgb2=[0.1, 0.15, 0.2], width=512, height=512,
    )  # fmt: skip
    mat = scene.add_material(name="floor_mat", texrepeat=[4, 4], reflectance=0.1)
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "floor_tex"
    # Floor: objects land on it (contype 1, conaffinity 0 ⇒ hands, conaffinity 0, never touch it).
    scene.worldbody.add_geom(
        name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[2.0, 2.0, 0.1], pos=[0.0, -0.5, 0.0],
        material="floor_mat", contype=1, conaffinity=0,
    )  # fmt: skip
    scene.worldbody.add_light(
        name="key",
        pos=[0.0, -0.5, 3.0],
        dir=[0.0, 0.0, -1.0],
        type=int(mujoco.mjtLightType.mjLIGHT_DIRECTIONAL),
    )
    return scene


def _hand_source() -> tuple[mujoco.MjSpec, mujoco.MjsBody]:
    src = mujoco.MjSpec.from_file(str(hand_asset_dir() / "reach.xml"))
    for sensor in list(src.sensors):
        src.delete(sensor)
    for tendon in list(src.tendons):
        if not tendon.name.endswith("J1c"):
            src.delete(tendon)
    # Match the scene's globals so that attach has nothing to warn about.
    src.option.timestep = PHYSICS_DT
    src.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    src.option.iterations = 20
    for key in (
        "njmax",
        "nconmax",
        "nuser_jnt",
        "nuser_site",
        "nuser_tendon",
        "nuser_actuator",
        "nuser_sensor",
    ):
        setattr(src, key, -1)
    for body in src.bodies:
        body.gravcomp = 1.0
    mount = src.body("robot0:hand mount")
    mount.pos = [0.0, 0.0, 0.0]
    mount.alt.euler = [0.0, 0.0, 0.0]
    palm = src.body("robot0:palm")
    palm.add_site(name="robot0:S_palm_point", pos=list(PALM_POINT), size=[0.005, 0.0, 0.0], group=3)
    return src, mount


def add_hand(scene: mujoco.MjSpec, placement: HandPlacement) -> None:
    """Attach one hand (prefix ``placement.prefix``) with its base, actuators and sensors."""
    src, mount = _hand_source()
    p = placement.prefix
    quat = placement.mount_quat
    if placement.free_base:
        base = scene.worldbody.add_body(name=f"{p}base", pos=list(placement.pos), gravcomp=1.0)
        base.mass = 0.01
        base.inertia = [1e-5, 1e-5, 1e-5]
        base.explicitinertial = True
        pivot = quat_rotate(quat, HAND_PIVOT)
        axes = np.eye(3)
        for k, axis_name in enumerate("xyz"):
            base.add_joint(
                name=f"{p}base_{axis_name}", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=list(axes[k]),
                armature=0.01, damping=1.0,
            )  # fmt: skip
        for k, axis_name in enumerate("xyz"):
            base.add_joint(
                name=f"{p}base_r{axis_name}", type=mujoco.mjtJoint.mjJNT_HINGE, axis=list(axes[k]),
                pos=list(pivot), armature=0.01, damping=0.1,
            )  # fmt: skip
        frame = base.add_frame(pos=[0.0, 0.0, 0.0], quat=list(quat))
    else:
        frame = scene.worldbody.add_frame(pos=list(placement.pos), quat=list(quat))
    frame.attach_body(mount, p, "")
    if placement.free_base:
        for axis_name in ("x", "y", "z", "rx", "ry", "rz"):
            rot = axis_name.startswith("r")
            rng = placement.base_rot_range if rot else placement.base_pos_range
            limit = placement.base_torque if rot else placement.base_force
            act = scene.add_actuator(
                name=f"{p}A_base_{axis_name}", target=f"{p}base_{axis_name}",
                trntype=mujoco.mjtTrn.mjTRN_JOINT, ctrlrange=[-rng, rng], ctrllimited=True,
                forcerange=[-limit, limit], forcelimited=True,
            )  # fmt: skip
            act.set_to_position(kp=placement.base_kp_rot if rot else placement.base_kp, dampratio=1.0)
    add_hand_sensors(scene, p)


def add_hand_sensors(scene: mujoco.MjSpec, prefix: str) -> None:
    """Sensors the observations read: fingertip frames and wrenches, mount pose, palm point, joint forces.

    Names are ``{prefix}tip{k}_{pos,quat,linvel,angvel,force,torque}``, ``{prefix}mount_{pos,quat}``,
    ``{prefix}palm_pos`` and ``{prefix}jfrc_{joint}``.
    """
    xbody = mujoco.mjtObj.mjOBJ_XBODY
    site = mujoco.mjtObj.mjOBJ_SITE
    s = mujoco.mjtSensor
    for k, (body, tip_site) in enumerate(zip(FINGERTIP_BODIES, FINGERTIP_SITES, strict=True)):
        b = f"{prefix}robot0:{body}"
        for kind, typ in (("pos", s.mjSENS_FRAMEPOS), ("quat", s.mjSENS_FRAMEQUAT),
                          ("linvel", s.mjSENS_FRAMELINVEL), ("angvel", s.mjSENS_FRAMEANGVEL)):  # fmt: skip
            scene.add_sensor(name=f"{prefix}tip{k}_{kind}", type=typ, objtype=xbody, objname=b)
        sname = f"{prefix}robot0:{tip_site}"
        scene.add_sensor(name=f"{prefix}tip{k}_force", type=s.mjSENS_FORCE, objtype=site, objname=sname)
        scene.add_sensor(name=f"{prefix}tip{k}_torque", type=s.mjSENS_TORQUE, objtype=site, objname=sname)
    mount = f"{prefix}robot0:hand mount"
    scene.add_sensor(name=f"{prefix}mount_pos", type=s.mjSENS_FRAMEPOS, objtype=xbody, objname=mount)
    scene.add_sensor(name=f"{prefix}mount_quat", type=s.mjSENS_FRAMEQUAT, objtype=xbody, objname=mount)
    scene.add_sensor(
        name=f"{prefix}palm_pos", type=s.mjSENS_FRAMEPOS, objtype=site, objname=f"{prefix}robot0:S_palm_point"
    )
    for joint in HAND_JOINTS:
        scene.add_sensor(
            name=f"{prefix}jfrc_{joint}", type=s.mjSENS_JOINTACTFRC, objtype=mujoco.mjtObj.mjOBJ_JOINT,
            objname=f"{prefix}robot0:{joint}",
        )  # fmt: skip
