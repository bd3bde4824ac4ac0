"""Batched stepping: N copies of one task's scene advanced by `mujoco.rollout` in C++ threads.

The batch lives in one array of MuJoCo full-physics states ``[N, nstate]`` (time, qpos, qvel, act,
...). A control step is one `mujoco.rollout.Rollout` call of ``substeps`` physics steps with the
same controls, on the persistent thread pool; the GIL is released for the whole batch, so nothing
per environment runs in Python (`RolloutPhysics`, the default and the reference). With
``backend="warp"`` the same states are stepped by MuJoCo Warp's kernels on a Warp device instead
(`sim.warp_physics`). Observations, rewards and resets are then computed on the whole batch with
numpy (`sim.tasks.base`), the same code for both backends.

Sensor timing: a sensor read out of `mj_step` is evaluated at the start of that physics step, so
the frame sensors in observations (fingertip poses and velocities, hand root pose, palm point) and
the force sensors describe the state one physics substep (1/120 s) before the state reached. Joint,
object and goal terms are read from the state itself and are exact, and so are ``info["qpos"]``,
``info["qvel"]`` and ``info["joint_pos"]``. The first observation of an episode has exact poses,
zero velocities (the state is at rest) and zero forces (no step has run yet).

Determinism: environment ``i`` draws its resets from its own generator
``SeedSequence(seed, spawn_key=(i,))``, so results do not depend on the thread count, on the
number of environments, or on the order of resets.
"""

from __future__ import annotations

import os
from dataclasses import fields
from typing import TYPE_CHECKING, Any

import mujoco
import mujoco.rollout
import numpy as np
from numpy.typing import NDArray

from sim.tasks.base import BatchState, Task

if TYPE_CHECKING:
    from sim.warp_physics import WarpPhysics

_FULL = mujoco.mjtState.mjSTATE_FULLPHYSICS
_CTRL = int(mujoco.mjtState.mjSTATE_CTRL.value)


def default_threads() -> int:
    """Threads for stepping: ``DEXPREFS_SIM_THREADS`` or the number of CPUs."""
    env = os.environ.get("DEXPREFS_SIM_THREADS")
    return max(1, int(env)) if env else max(1, os.cpu_count() or 1)


def _rows(st: BatchState, idx: NDArray[np.int64]) -> BatchState:
    return BatchState(**{f.name: getattr(st, f.name)[idx] for f in fields(BatchState)})


class RolloutPhysics:
    """The C backend: ``mujoco.rollout`` advancing every environment's full-physics state.

    `advance(states [N, nstate], ctrl [N, nu], dirty [N])` runs ``substeps`` physics steps of
    every row of ``states`` under ``ctrl`` on the persistent thread pool, overwrites ``states``
    with the states reached and returns ``(sensordata [N, nsensordata], unstable [N] bool)``:
    the last substep's sensors, and the rows MuJoCo reset to ``qpos0`` inside ``mj_step`` because
    they diverged. ``dirty`` is not needed: every call starts from ``states`` as they are.
    """

    def __init__(self, model: mujoco.MjModel, num_envs: int, substeps: int, nthread: int) -> None:
        self.model, self.substeps, self.nthread = model, substeps, nthread
        # nthread=0 runs the rollout in the calling thread (still without the GIL).
        self._rollout: mujoco.rollout.Rollout | None = mujoco.rollout.Rollout(
            nthread=nthread if nthread > 1 else 0
        )
        self._rdatas = [mujoco.MjData(model) for _ in range(nthread)]
        self._models = [model] * num_envs
        nstate = mujoco.mj_stateSize(model, _FULL)
        self._out_state = np.zeros((num_envs, substeps, nstate))
        self._out_sens = np.zeros((num_envs, substeps, model.nsensordata))
        self._control = np.zeros((num_envs, substeps, model.nu))

    def advance(
        self, states: NDArray[np.float64], ctrl: NDArray[np.float64], dirty: NDArray[np.bool_]
    ) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        if self._rollout is None:
            raise RuntimeError("the environment is closed")
        self._control[:] = ctrl[:, None, :]
        t_expected = states[:, 0] + (self.substeps - 0.5) * self.model.opt.timestep
        self._rollout.rollout(
            self._models,
            self._rdatas,
            states,
            self._control,
            control_spec=_CTRL,
            skip_checks=True,
            nstep=self.substeps,
            state=self._out_state,
            sensordata=self._out_sens,
        )
        states[:] = self._out_state[:, -1]
        # MuJoCo resets a diverging simulation to qpos0 and time 0 inside mj_step: catch that here.
        return self._out_sens[:, -1], states[:, 0] < t_expected

    def close(self) -> None:
        """Stop the stepping threads."""
        if self._rollout is not None:
            self._rollout.close()
            self._rollout = None


class VecEnv:
    """``num_envs`` environments of one task with auto-reset.

    ``step(actions [N, act_dim])`` returns ``obs [N, obs_dim] float32``, ``reward [N] float32``,
    ``done [N] bool`` and ``info`` with ``success`` (latched over the episode), ``success_score``
    (the episode's best success score in [0, 1]: ``success`` as 0/1, except PushBlock's 0.5 for one
    block of two), ``step_success`` (this step's success test alone), ``truncated``, ``joint_pos [N, n_hands, 24]``,
    ``hand_actions [N, n_hands, 20]``, ``qpos [N, nq]``, ``qvel [N, nv]``, ``hand_torques`` and
    ``hand_qvel [N, n_hands * 24]`` (actuator force and velocity at each hand joint, for the
    reward-engineering baseline), ``unstable`` and ``final_obs``, all describing the state reached
    before any reset; obs rows of done envs already start the next episode (unless
    ``autoreset=False``).
    """

    def __init__(
        self,
        task: Task,
        num_envs: int = 1,
        seed: int = 0,
        *,
        nthread: int | None = None,
        autoreset: bool = True,
        backend: str = "mujoco",
        device: str | None = None,
        warp_buffers: dict[str, int] | None = None,
    ) -> None:
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        self.task = task
        self.model: mujoco.MjModel = task.build_model()
        self.num_envs = num_envs
        self.obs_dim = task.obs_dim
        self.act_dim = task.act_dim
        self.n_hands = task.n_hands
        self.episode_length = task.episode_length
        self.task_name = task.name
        self.autoreset = autoreset
        m, n = self.model, num_envs
        self._substeps = task.config.substeps
        self._timeout = task.episode_length - task.config.timeout_margin
        self._states = np.zeros((n, mujoco.mj_stateSize(m, _FULL)))
        self._qpos_cols = slice(1, 1 + m.nq)  # full-physics state: time, qpos, qvel, act, ...
        self._qvel_cols = slice(1 + m.nq, 1 + m.nq + m.nv)
        # Rows set on the host (resets, new goals, set_state) since the last step.
        self._dirty = np.ones(n, dtype=bool)
        self._scratch = mujoco.MjData(m)
        self.backend = backend
        self._physics: RolloutPhysics | WarpPhysics
        if backend == "mujoco":
            self.nthread = max(1, min(nthread or default_threads(), num_envs))
            self._physics = RolloutPhysics(m, n, self._substeps, self.nthread)
        elif backend == "warp":
            from sim.warp_physics import WarpPhysics

            self.nthread = 1
            self._physics = WarpPhysics(m, n, self._substeps, device=device, **(warp_buffers or {}))
        else:
            raise ValueError(f"backend must be 'mujoco' or 'warp', got {backend!r}")
        self.state = BatchState(
            qpos=np.zeros((n, m.nq)),
            qvel=np.zeros((n, m.nv)),
            sensordata=np.zeros((n, m.nsensordata)),
            goal_pos=np.zeros((n, task.n_objects, 3)),
            goal_quat=np.tile(np.array([1.0, 0.0, 0.0, 0.0]), (n, task.n_objects, 1)),
            palm0=np.zeros((n, task.n_hands, 3)),
            actions=np.zeros((n, task.act_dim)),
            progress=np.zeros(n, dtype=np.int64),
            success=np.zeros(n, dtype=bool),
            score=np.zeros(n),
        )
        self._seed(seed)
        self._reset_rows(np.arange(n))

    # ------------------------------------------------------------------ public API
    def reset(self, seed: int | None = None) -> NDArray[np.float32]:
        """Reset every environment (reseeding first if ``seed`` is given); returns ``obs [N, obs_dim]``."""
        if seed is not None:
            self._seed(seed)
        self._reset_rows(np.arange(self.num_envs))
        return self.task.observe(self.state)

    def step(
        self, actions: NDArray[np.floating[Any]]
    ) -> tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.bool_], dict[str, NDArray[Any]]]:
        """One 60 Hz control step of every environment; see the class docstring."""
        a = np.asarray(actions, dtype=np.float64)
        if a.shape != (self.num_envs, self.act_dim):
            raise ValueError(
                f"{self.task_name}: actions must have shape ({self.num_envs}, {self.act_dim}), got {a.shape}"
            )
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{self.task_name}: actions contain NaN or inf")
        a = np.clip(a, -1.0, 1.0)
        task, st = self.task, self.state
        unstable = self._run(task.actions_to_ctrl(a))
        st.actions = a
        st.progress += 1
        res = task.evaluate(st)
        st.success |= res.success
        np.maximum(st.score, res.score if res.score.size else res.success, out=st.score)
        terminated = res.terminated | unstable
        timeout = st.progress >= self._timeout
        done = terminated | timeout
        reward = res.reward.astype(np.float32)
        obs = task.observe(st)
        info: dict[str, NDArray[Any]] = {
            "success": st.success.copy(),
            "success_score": st.score.astype(np.float32),
            "step_success": res.success.copy(),
            "truncated": timeout & ~terminated,
            "joint_pos": task.obs_joint_pos(obs),
            "hand_actions": task.hand_actions(a).astype(np.float32),
            "qpos": st.qpos.copy(),
            "qvel": st.qvel.copy(),
            "hand_torques": task.hand_torques(st),
            "hand_qvel": task.hand_qvel(st),
            "unstable": unstable,
            "final_obs": obs.copy(),
        }
        if res.goal_reached.any():
            rows = np.flatnonzero(res.goal_reached & ~done)
            self._new_goals(rows)
            obs[rows] = task.observe(_rows(st, rows))
        if self.autoreset and done.any():
            rows = np.flatnonzero(done)
            self._reset_rows(rows)
            obs[rows] = task.observe(_rows(st, rows))
        return obs, reward, done, info

    def set_state(
        self,
        rows: NDArray[np.int64] | list[int],
        qpos: NDArray[np.float64],
        qvel: NDArray[np.float64] | None = None,
    ) -> None:
        """Overwrite ``qpos`` (and ``qvel``, else zero) of some environments, e.g. to teleport an object.

        Goals, progress and the success latch are kept; sensors are recomputed (`mj_forward`).
        """
        rows = np.atleast_1d(np.asarray(rows, dtype=np.int64))
        qpos = np.atleast_2d(qpos)
        qvel_rows = None if qvel is None else np.atleast_2d(qvel)
        for j, i in enumerate(rows):
            self._load(int(i), qpos[j], None if qvel_rows is None else qvel_rows[j])

    def close(self) -> None:
        """Stop the stepping threads (C backend) or let the device arrays go (Warp)."""
        self._physics.close()

    def __enter__(self) -> VecEnv:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ internals
    def _seed(self, seed: int) -> None:
        self._rngs = [
            np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(i,))) for i in range(self.num_envs)
        ]

    def _load(
        self, i: int, qpos: NDArray[np.float64], qvel: NDArray[np.float64] | None, exact: bool = True
    ) -> None:
        """Put one environment in a fresh physics state and evaluate its sensors there.

        ``exact`` runs `mj_forward` (every sensor). Otherwise, for resets (qvel = 0), only the
        kinematics and the position sensors are computed: velocity sensors are exactly 0 at rest,
        and the force sensors (acceleration stage) read 0 until the first step.
        """
        m, d, st = self.model, self._scratch, self.state
        mujoco.mj_resetData(m, d)
        d.qpos[:] = qpos
        if qvel is not None:
            d.qvel[:] = qvel
        if exact:
            mujoco.mj_forward(m, d)
        else:
            mujoco.mj_kinematics(m, d)
            mujoco.mj_sensorPos(m, d)
        mujoco.mj_getState(m, d, self._states[i], _FULL)
        self._dirty[i] = True
        st.qpos[i] = d.qpos
        st.qvel[i] = d.qvel
        st.sensordata[i] = d.sensordata

    def _reset_rows(self, rows: NDArray[np.int64]) -> None:
        st, task = self.state, self.task
        for i in rows:
            sample = task.sample_reset(self._rngs[i])
            self._load(int(i), sample.qpos, None, exact=False)
            st.goal_pos[i] = sample.goal_pos
            st.goal_quat[i] = sample.goal_quat
        st.palm0[rows] = task.palm_points(st.sensordata[rows])
        st.actions[rows] = 0.0
        st.progress[rows] = 0
        st.success[rows] = False
        st.score[rows] = 0.0

    def _new_goals(self, rows: NDArray[np.int64]) -> None:
        """Draw new goal orientations (ShadowHand), also into the goal markers' qpos."""
        st, task = self.state, self.task
        for i in rows:
            for k in range(task.n_objects):
                q = task.sample_goal_quat(k, self._rngs[i])
                st.goal_quat[i, k] = q
                g = task.goal_qadr[k]
                st.qpos[i, g + 3 : g + 7] = q
                self._states[i, 1 + g + 3 : 1 + g + 7] = q
            self._dirty[i] = True

    def _run(self, ctrl: NDArray[np.float64]) -> NDArray[np.bool_]:
        """Advance every environment by ``substeps`` physics steps; returns which went unstable."""
        sensordata, unstable = self._physics.advance(self._states, ctrl, self._dirty)
        self._dirty[:] = False
        st = self.state
        st.qpos[:] = self._states[:, self._qpos_cols]
        st.qvel[:] = self._states[:, self._qvel_cols]
        st.sensordata[:] = sensordata
        return unstable
