"""The catch family: free-base hands throw and catch eggs, pens or balls (Bi-DexHands and the fork).

Common deviation (all tasks here): Bi-DexHands pushes each forearm with a force
``a[0:3]·dt·transition_scale·1e5`` N and a torque ``a[3:6]·dt·orientation_scale·1e3`` N·m on a
heavily damped free body. Here each hand sits on 3 slide + 3 hinge joints driven by position
actuators: ``a[0:3]`` sets a target offset ``a·0.1`` m along world x, y, z from the start pose and
``a[3:6]`` target angles ``a·0.5`` rad about world x, y, z through the hand's centre; the
actuators' force and torque limits are Bi-DexHands' maxima for the task, so the hands are no
stronger than upstream. Hands carry ``gravcomp`` (Bi-DexHands disables their gravity).

Base-drift resets ("palm drifts ≥ r from its start") measure the palm point (``hand_pos``) from
where it was at reset, not from upstream's hard-coded points.
"""

from __future__ import annotations

import numpy as np

from sim.hands import CONTROL_DT, HandPlacement
from sim.rewards import (
    catch_reward,
    catch_success,
    two_catch_abreast_reward,
    two_catch_reward,
    two_catch_success,
)
from sim.tasks.base import BOOL, F64, BatchState, ObjectSlot, Task, TaskConfig


def free_hand(
    prefix: str,
    pos: tuple[float, float, float],
    euler_zyx: tuple[float, float, float] = (0.0, 0.0, 0.0),
    transition_scale: float = 0.05,
    orientation_scale: float = 0.5,
    pos_range: float = 0.1,
) -> HandPlacement:
    """A free-base hand whose base force and torque limits are Bi-DexHands' maxima.

    The position gains are stiff enough to reach those limits at half the target range (and at
    least 2000 N/m, 100 N·m/rad), so a stronger upstream base is also a faster one here.
    ``pos_range`` is the base's reach along each world axis (0.1 m for the catch family; the table
    tasks need more to get down to and along the table).
    """
    force = CONTROL_DT * transition_scale * 1e5
    torque = CONTROL_DT * orientation_scale * 1e3
    rot_range = 0.5
    return HandPlacement(
        prefix,
        pos,
        euler_zyx,
        free_base=True,
        base_pos_range=pos_range,
        base_rot_range=rot_range,
        base_force=force,
        base_torque=torque,
        base_kp=max(2000.0, force / (0.5 * pos_range)),
        base_kp_rot=max(100.0, torque / (0.5 * rot_range)),
    )


class CatchTask(Task):
    """One-object catch: reward ``exp(−0.2·(s·d + rot))``, success ``d < 0.03``."""

    dist_scale: float = 50.0
    drop_z: float = 0.2
    drift_limit: float | None = None

    def _get_reward(self, d: F64, rot: F64, st: BatchState) -> F64:
        return catch_reward(d[:, 0], rot[:, 0], self.dist_scale)

    def _get_success(self, d: F64, rot: F64) -> BOOL:
        return catch_success(d[:, 0])

    def _get_terminated(self, obj_pos: F64, st: BatchState) -> BOOL:
        dropped = np.any(obj_pos[:, :, 2] <= self.drop_z, axis=1)
        if self.drift_limit is None:
            return dropped
        drift = np.linalg.norm(self.palm_points(st.sensordata) - st.palm0, axis=-1)
        return dropped | np.any(drift >= self.drift_limit, axis=1)


class CatchUnderarm(CatchTask):
    """Toss the egg underarm from hand 0 to hand 1 (Bi-DexHands ``shadow_hand_catch_underarm.py``).

    - Hands: H0 (0, 0, 0.5); H1 (0, −1.15, 0.5) turned π about z; free bases, transition scale
      0.05 (≤ 83 N), orientation scale 0.5 (≤ 8.3 N·m).
    - Egg at (0, −0.39, 0.54) ± 0.01, goal y − 0.4 = (0, −0.79, 0.54); random orientations.
    - Actions 52 (per hand: base 3 + 3, fingers 20). Observations 422.
    - Reward ``exp(−0.2·(50·d + rot))``; success ``d < 0.03``; reset at egg z ≤ 0.1 or 75 steps.

    Deviations: the position-actuated base (module docstring).
    """

    name = "CatchUnderarm"
    drop_z = 0.1

    @classmethod
    def default_config(cls) -> TaskConfig:
        return TaskConfig(
            hands=(free_hand("R/", (0.0, 0.0, 0.5)), free_hand("L/", (0.0, -1.15, 0.5), (0.0, 0.0, np.pi))),
            objects=(ObjectSlot("egg", (0.0, -0.39, 0.54), (0.0, -0.79, 0.54)),),
            episode_length=75,
            dof_noise=0.2,
            pos_noise=0.01,
        )


class CatchOver2Underarm(CatchTask):
    """Throw the egg overarm from an upright hand 0 down to the palm of hand 1.

    - Hands: H0 (0, 0, 0.5) with euler (1.67, 3.14, 0) (upright); H1 (0, −0.8, 0.5) turned π;
      transition 0.1 (≤ 167 N), orientation 2 (≤ 33 N·m).
    - Egg at (0, 0.05, 1.0); goal y − 0.45, z − 0.45 = (0, −0.4, 0.55).
    - Reward ``exp(−0.2·(20·d + rot))``; success ``d < 0.03``; reset when either palm drifts
      ≥ 0.1 m, the egg's z ≤ 0.3, or after 75 steps. Observations 422, actions 52.

    Deviations: the position-actuated base; drift measured from the palms' start points.
    """

    name = "CatchOver2Underarm"
    dist_scale = 20.0
    drop_z = 0.3
    drift_limit = 0.1

    @classmethod
    def default_config(cls) -> TaskConfig:
        return TaskConfig(
            hands=(
                free_hand("R/", (0.0, 0.0, 0.5), (1.67, 3.14, 0.0), 0.1, 2.0),
                free_hand("L/", (0.0, -0.8, 0.5), (0.0, 0.0, np.pi), 0.1, 2.0),
            ),
            objects=(ObjectSlot("egg", (0.0, 0.05, 1.0), (0.0, -0.4, 0.55)),),
            episode_length=75,
        )


class CatchAbreast(CatchTask):
    """Two hands side by side, fingers along −x; throw the egg sideways from hand 0 to hand 1.

    - Hands: H0 (0, −0.55, 0.5) euler (0, 0.3925, −1.57); H1 (0, −1.15, 0.5) euler
      (0, −0.3925, −1.57); transition 0.5 (≤ 833 N), orientation 1 (≤ 16.7 N·m).
    - Egg at (−0.39, −0.55, 0.54); goal y − 0.6 = (−0.39, −1.15, 0.54).
    - Reward ``exp(−0.2·(50·d + rot))``; success ``d < 0.03``; reset on palm drift ≥ 0.1 m,
      egg z ≤ 0.2, or 150 steps. Observations 422, actions 52.

    Deviations: the position-actuated base; drift measured from the palms' start points.
    """

    name = "CatchAbreast"
    drift_limit = 0.1

    @classmethod
    def default_config(cls) -> TaskConfig:
        return TaskConfig(
            hands=(
                free_hand("R/", (0.0, -0.55, 0.5), (0.0, 0.3925, -1.57), 0.5, 1.0),
                free_hand("L/", (0.0, -1.15, 0.5), (0.0, -0.3925, -1.57), 0.5, 1.0),
            ),
            objects=(ObjectSlot("egg", (-0.39, -0.55, 0.54), (-0.39, -1.15, 0.54)),),
            episode_length=150,
        )


class TwoCatchUnderarm(CatchTask):
    """Both hands throw an egg to each other at once (Bi-DexHands ``two_catch_underarm``).

    - Hands as CatchUnderarm. Egg 0 at (0, −0.39, 0.54) → goal (0, −0.79, 0.54); egg 1 at
      (0, −0.76, 0.54) → goal (0, −0.36, 0.54); positions ± 0.01, random orientations.
    - Reward ``exp(−0.2(50 d₁ + rot₁)) + exp(−0.2(50 d₂ + rot₂))``; success ``d₁ + d₂ < 0.06``;
      reset when either egg's z ≤ 0.2, or 75 steps. Observations 446, actions 52.

    Deviations: the position-actuated base; egg 1's start and both goals mirror egg 0's about the
    midpoint of the two palms (TASKS.md gives only egg 0's).
    """

    name = "TwoCatchUnderarm"

    @classmethod
    def default_config(cls) -> TaskConfig:
        return TaskConfig(
            hands=(free_hand("R/", (0.0, 0.0, 0.5)), free_hand("L/", (0.0, -1.15, 0.5), (0.0, 0.0, np.pi))),
            objects=(
                ObjectSlot("egg", (0.0, -0.39, 0.54), (0.0, -0.79, 0.54)),
                ObjectSlot("egg", (0.0, -0.76, 0.54), (0.0, -0.36, 0.54)),
            ),
            episode_length=75,
            dof_noise=0.2,
            pos_noise=0.01,
        )

    def _get_reward(self, d: F64, rot: F64, st: BatchState) -> F64:
        return two_catch_reward(d[:, 0], rot[:, 0], d[:, 1], rot[:, 1], self.dist_scale)

    def _get_success(self, d: F64, rot: F64) -> BOOL:
        return two_catch_success(d[:, 0], d[:, 1])


class CatchUnderarmPen(CatchTask):
    """Unseen (fork): CatchUnderarm with a pen, H1 at y = −1.0 and the goal at y − 0.25.

    - Pen (capsule r 0.008, half-length 0.1) at (0, −0.39, 0.55) (the fork's hand z + 0.05),
      goal (0, −0.64, 0.55); start and
      goal orientations from ``randomize_rotation_pen`` (lying roughly along the fingers).
    - Reward ``exp(−0.2·(50·d + rot))``; success ``d < 0.03``; reset at pen z ≤ 0.1 or 75 steps.
      Observations 422, actions 52.

    Deviations: the position-actuated base; the reset noise (joints 0.2, position 0.01) is
    CatchUnderarm's, from which the fork derives this task.
    """

    name = "CatchUnderarmPen"
    drop_z = 0.1

    @classmethod
    def default_config(cls) -> TaskConfig:
        return TaskConfig(
            hands=(free_hand("R/", (0.0, 0.0, 0.5)), free_hand("L/", (0.0, -1.0, 0.5), (0.0, 0.0, np.pi))),
            objects=(ObjectSlot("pen", (0.0, -0.39, 0.55), (0.0, -0.64, 0.55), rotation="pen"),),
            episode_length=75,
            dof_noise=0.2,
            pos_noise=0.01,
        )


class CatchAbreastPen(CatchTask):
    """Unseen (fork): CatchAbreast with a pen, H1 at y = −1.0, pen at hand z + 0.07, goal y − 0.45.

    - Pen at (−0.39, −0.55, 0.57) → goal (−0.39, −1.0, 0.57), ``randomize_rotation_pen``.
    - Reward ``exp(−0.2·(50·d + rot))``; success ``d < 0.03``; reset on palm drift ≥ 0.2 m, pen
      z ≤ 0.2, or 150 steps. Observations 422, actions 52.

    Deviations: the position-actuated base; drift measured from the palms' start points.
    """

    name = "CatchAbreastPen"
    drift_limit = 0.2

    @classmethod
    def default_config(cls) -> TaskConfig:
        return TaskConfig(
            hands=(
                free_hand("R/", (0.0, -0.55, 0.5), (0.0, 0.3925, -1.57), 0.5, 1.0),
                free_hand("L/", (0.0, -1.0, 0.5), (0.0, -0.3925, -1.57), 0.5, 1.0),
            ),
            objects=(ObjectSlot("pen", (-0.39, -0.55, 0.57), (-0.39, -1.0, 0.57), rotation="pen"),),
            episode_length=150,
        )


class TwoCatchAbreast(CatchTask):
    """Unseen (fork): two hands side by side, palms up, swap two balls.

    - Hands: H0 (0, −0.55, 0.5) euler (0, 0, −1.57); H1 (0, −1.15, 0.48), palm up (below);
      transition 0.5, orientation 1 (as CatchAbreast).
    - Balls (radius 0.03 m, density 250: the fork's ``create_sphere``) at (−0.39, −0.55, 0.56) and
      (−0.39, −1.15, 0.56); goals swapped.
    - Reward ``exp(−0.2·50·(d₁ + d₂))`` (no rotation term); success ``d₁ + d₂ < 0.06``; reset on
      palm drift ≥ 0.2 m, either ball's z ≤ 0.2, or 250 steps. Observations 446, actions 52.

    Deviations: the fork's second hand is a left hand (``shadow_hand_left.xml``) turned by
    euler (0, 3.14, −1.57), which holds its palm up under the ball; there is no left hand in the
    packaged model, so H1 is a right hand with euler (0, 0, −1.57) (palm up, thumb on the other
    side). Also the position-actuated base; drift from the palms' start points; the force limits
    and the success rule are taken from CatchAbreast and TwoCatchUnderarm (TASKS.md lists neither).
    """

    name = "TwoCatchAbreast"
    drift_limit = 0.2

    @classmethod
    def default_config(cls) -> TaskConfig:
        return TaskConfig(
            hands=(
                free_hand("R/", (0.0, -0.55, 0.5), (0.0, 0.0, -1.57), 0.5, 1.0),
                free_hand("L/", (0.0, -1.15, 0.48), (0.0, 0.0, -1.57), 0.5, 1.0),
            ),
            objects=(
                ObjectSlot("ball", (-0.39, -0.55, 0.56), (-0.39, -1.15, 0.56)),
                ObjectSlot("ball", (-0.39, -1.15, 0.56), (-0.39, -0.55, 0.56)),
            ),
            episode_length=250,
        )

    def _get_reward(self, d: F64, rot: F64, st: BatchState) -> F64:
        return two_catch_abreast_reward(d[:, 0], d[:, 1])

    def _get_success(self, d: F64, rot: F64) -> BOOL:
        return two_catch_success(d[:, 0], d[:, 1])
