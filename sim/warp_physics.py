"""MuJoCo Warp physics for `sim.vec.VecEnv`: every environment is one world of one batched `Data`.

`VecEnv(task, n, backend="warp", device=...)` steps its ``n`` environments with MuJoCo Warp's
kernels (``mujoco_warp.step``) on a Warp device: ``"cpu"`` (for tests; Warp's CPU kernels are
single-threaded, so this is slower than the C backend) or ``"cuda"`` / ``"cuda:N"``. The model is
put on the device once; each world keeps its state there between control steps. Observations,
rewards and resets stay the C backend's numpy code, on a host copy of ``qpos``, ``qvel`` and
``sensordata`` pulled once per control step.

Differences from the C backend (`sim.vec.RolloutPhysics`), which stays the reference:
- MuJoCo Warp computes in float32, so states drift apart from C's float64 within a few steps
  (measured on HandOver: qpos within 1e-6 after one control step from rest, within a few 1e-3
  after ten steps of random actions); results are reproducible on one device, not across them.
- Buffers are fixed: ``njmax`` constraint rows and ``nconmax`` contacts per world. A step that
  needs more raises `WarpBufferOverflow` naming the buffer; nothing is dropped silently.
- A world whose accelerations go bad (NaN, inf or huge: MuJoCo Warp's ``BADQACC``) is put back
  at the model's rest state and reported unstable, as C's ``mj_step`` does for a diverging
  simulation; the other worlds go on untouched.

Like the C backend, each control step starts from a zero solver warm start: ``mujoco.rollout``
clears it for every call, and keeping the two alike keeps their trajectories comparable.
"""

from __future__ import annotations

import functools
import os
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

NJMAX = 256
"""Constraint rows per world. The dual-hand tasks peak at 106-122 (HandOver, CatchUnderarm)."""

NCONMAX = 64
"""Contacts per world (pooled over worlds). HandOver holds 2-15 per world in play."""


class WarpUnavailable(RuntimeError):
    """``backend="warp"`` was asked for where `mujoco_warp` / `warp` are not installed."""


class WarpBufferOverflow(RuntimeError):
    """A step needed more constraint rows or contacts than the world's buffers hold."""


def _import_warp() -> tuple[Any, Any]:
    try:
        import warp

        # Warp logs a banner and each kernel build at INFO; DEXPREFS_WARP_VERBOSE=1 keeps them.
        if os.environ.get("DEXPREFS_WARP_VERBOSE", "") != "1":
            warp.config.log_level = warp.LOG_WARNING
        import mujoco_warp
    except ImportError as exc:
        raise WarpUnavailable(
            f"backend='warp' needs mujoco-warp and warp-lang: pip install -e '.[gpu]' ({exc})"
        ) from None
    return warp, mujoco_warp


def _overflow_names(flags: int, overflow_type: Any) -> list[str]:
    return [member.name for member in overflow_type if member.value and flags & member.value]


class WarpPhysics:
    """``num_envs`` worlds of one model on a Warp device; see the module docstring.

    `advance(states [N, nstate], ctrl [N, nu], dirty [N])` is `sim.vec.RolloutPhysics`'s contract:
    the rows of ``states`` (MuJoCo full-physics states: time, qpos, qvel) marked ``dirty`` were set
    on the host since the last step and are written to their worlds first; every world then runs
    ``substeps`` physics steps under ``ctrl``, ``states`` is overwritten with the states reached,
    and the call returns ``(sensordata [N, nsensordata], unstable [N] bool)``.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        num_envs: int,
        substeps: int,
        *,
        device: str | None = None,
        njmax: int = NJMAX,
        nconmax: int = NCONMAX,
    ) -> None:
        wp, mjw = _import_warp()
        self._wp, self._mjw = wp, mjw
        if model.na or model.nmocap or model.nplugin:
            raise ValueError("backend='warp' steps models whose full-physics state is time, qpos and qvel")
        try:
            self.device = wp.get_device(device or "cpu")
        except (RuntimeError, ValueError) as exc:
            raise WarpUnavailable(f"Warp device {device!r} is not available: {exc}") from None
        self.num_envs, self.substeps = num_envs, substeps
        self.njmax, self.nconmax = njmax, nconmax
        self._nq, self._nv = model.nq, model.nv
        with wp.ScopedDevice(self.device):
            self._model = mjw.put_model(model)
            # The overflow bits are recorded whatever this says; WarpBufferOverflow reports them.
            self._model.opt.warn_overflow = 0
            self._data = mjw.make_data(model, nworld=num_envs, nconmax=nconmax, njmax=njmax)
        self._overflow_type = mjw._src.types.OverflowType
        self._buffer_flags = int(
            self._overflow_type.ALL
            & ~self._overflow_type.BADQACC
            & ~self._overflow_type.ITERATIONS
            & ~self._overflow_type.LS_ITERATIONS
        )
        self._qpos0 = np.asarray(model.qpos0, dtype=np.float64)
        self._scatter = _scatter_rows_kernel(wp)

    def advance(
        self, states: NDArray[np.float64], ctrl: NDArray[np.float64], dirty: NDArray[np.bool_]
    ) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        wp, mjw, d = self._wp, self._mjw, self._data
        nq, nv = self._nq, self._nv
        with wp.ScopedDevice(self.device):
            rows = np.flatnonzero(dirty)
            if rows.size:
                self._write_rows(rows, states[rows])
            d.ctrl.assign(wp.array(ctrl, dtype=wp.float32))
            d.qacc_warmstart.zero_()
            for _ in range(self.substeps):
                mjw.step(self._model, d)
            flags = d.overflow.numpy()
            if np.any(flags & self._buffer_flags):
                bad = int(np.bitwise_or.reduce(flags & self._buffer_flags))
                raise WarpBufferOverflow(
                    f"MuJoCo Warp buffers overflowed ({', '.join(_overflow_names(bad, self._overflow_type))}) "
                    f"with njmax={self.njmax} rows and nconmax={self.nconmax} contacts per world; "
                    "make the env with larger njmax / nconmax"
                )
            states[:, 0] = d.time.numpy()
            states[:, 1 : 1 + nq] = d.qpos.numpy()
            states[:, 1 + nq : 1 + nq + nv] = d.qvel.numpy()
            sensordata = d.sensordata.numpy().astype(np.float64)
            unstable = (flags & int(self._overflow_type.BADQACC)) != 0
            unstable |= ~np.isfinite(states[:, 1 : 1 + nq + nv]).all(axis=1)
            if unstable.any():
                rows = np.flatnonzero(unstable)
                states[rows] = 0.0
                states[rows, 1 : 1 + nq] = self._qpos0
                sensordata[rows] = 0.0
                self._write_rows(rows, states[rows])
        return sensordata, unstable

    def _write_rows(self, rows: NDArray[np.int64], row_states: NDArray[np.float64]) -> None:
        """Put full-physics states into some worlds (time, qpos, qvel) and clear their overflow bits."""
        wp, d = self._wp, self._data
        nq, nv = self._nq, self._nv
        index = wp.array(rows.astype(np.int32), dtype=wp.int32)
        for target, cols in ((d.qpos, slice(1, 1 + nq)), (d.qvel, slice(1 + nq, 1 + nq + nv))):
            values = wp.array(np.ascontiguousarray(row_states[:, cols]), dtype=wp.float32)
            wp.launch(self._scatter, dim=values.shape, inputs=[index, values], outputs=[target])
        host_time = d.time.numpy().copy()
        host_time[rows] = row_states[:, 0]
        d.time.assign(wp.array(host_time, dtype=wp.float32))
        host_flags = d.overflow.numpy().copy()
        host_flags[rows] = 0
        d.overflow.assign(wp.array(host_flags, dtype=wp.int32))

    def close(self) -> None:
        """Nothing to stop: the device arrays are freed with this object."""


@functools.cache
def _scatter_rows_kernel(wp: Any) -> Any:
    """``out[index[i], j] = values[i, j]``: writes a few rows of a ``[nworld, k]`` device array."""

    @wp.kernel(enable_backward=False)
    def scatter_rows(
        index: wp.array(dtype=wp.int32),  # type: ignore[valid-type]
        values: wp.array2d(dtype=wp.float32),  # type: ignore[valid-type]
        out: wp.array2d(dtype=wp.float32),  # type: ignore[valid-type]
    ) -> None:
        i, j = wp.tid()
        out[index[i], j] = values[i, j]

    return scatter_rows
