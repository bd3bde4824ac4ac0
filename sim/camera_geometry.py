"""The geometry behind ``sim.cameras.fit_camera``: points that bound the moving geoms, the hands'
articulated trees and which way their fingers point, MuJoCo's free-camera axes, and the azimuth
that looks across the main horizontal axis of a set of points.

Pure functions of a model, its data and numpy arrays; no GL context.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

_SIGNS = np.array([[x, y, z] for x in (-1.0, 1.0) for y in (-1.0, 1.0) for z in (-1.0, 1.0)])


def geom_spheres(
    model: mujoco.MjModel, data: mujoco.MjData, geoms: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Points and radii that bound the geoms: the 8 corners of each geom's local bounding box
    (``geom_aabb``, radius 0), or its bounding sphere (``geom_rbound``) when it has no box."""
    aabb = np.asarray(model.geom_aabb[geoms], dtype=np.float64)  # [G, 6]: centre, half sizes
    pos = np.asarray(data.geom_xpos[geoms], dtype=np.float64)
    mat = np.asarray(data.geom_xmat[geoms], dtype=np.float64).reshape(-1, 3, 3)
    has_box = np.all(aabb[:, 3:] > 0, axis=1)
    local = aabb[:, None, :3] + _SIGNS[None] * aabb[:, None, 3:]  # [G, 8, 3]
    corners = pos[:, None, :] + np.einsum("gij,gkj->gki", mat, local)
    pts = [corners[has_box].reshape(-1, 3), pos[~has_box]]
    rb = np.asarray(model.geom_rbound[geoms], dtype=np.float64)[~has_box]
    rb[rb <= 0] = 0.01
    radii = np.concatenate([np.zeros(int(has_box.sum()) * 8), rb])
    return np.concatenate(pts), radii


def apply_pose(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    qpos: np.ndarray,
    mocap_pos: np.ndarray | None,
    mocap_quat: np.ndarray | None,
) -> None:
    """Put ``data`` in pose ``qpos`` (and the mocap bodies where given) and run forward kinematics."""
    data.qpos[:] = qpos
    if mocap_pos is not None and model.nmocap:
        data.mocap_pos[:] = mocap_pos
    if mocap_quat is not None and model.nmocap:
        data.mocap_quat[:] = mocap_quat
    mujoco.mj_kinematics(model, data)


def hand_roots(model: mujoco.MjModel) -> np.ndarray:
    """Root bodies of the articulated trees with at least 6 bodies (hands; objects are smaller)."""
    roots = np.asarray(model.body_rootid)[1:]
    ids, counts = np.unique(roots, return_counts=True)
    return ids[counts >= 6]


def reach_direction(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """Sum over articulated trees (hands) of (mean leaf body position - root body position), x-y only."""
    parents = np.asarray(model.body_parentid)
    has_child = np.zeros(model.nbody, dtype=bool)
    has_child[parents[1:]] = True
    roots = np.asarray(model.body_rootid)
    total = np.zeros(2)
    for root in hand_roots(model):
        members = np.nonzero(roots == root)[0]
        leaves = members[~has_child[members]]
        total += (data.xpos[leaves].mean(axis=0) - data.xpos[root])[:2]
    return total


def camera_axes(azimuth: float, elevation: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Forward, up and right unit vectors of MuJoCo's free camera (degrees in, as ``MjvCamera``)."""
    az, el = math.radians(azimuth), math.radians(elevation)
    fwd = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    up = np.array([-math.sin(el) * math.cos(az), -math.sin(el) * math.sin(az), math.cos(el)])
    return fwd, up, np.cross(fwd, up)


def auto_azimuth(xy: np.ndarray, weights: np.ndarray) -> float:
    """Azimuth (degrees) of a camera that looks perpendicular to the main horizontal axis of ``xy``."""
    if len(xy) < 2:
        return 90.0
    w = weights / weights.sum()
    mean = (xy * w[:, None]).sum(axis=0)
    d = xy - mean
    cov = (d * w[:, None]).T @ d
    evals, evecs = np.linalg.eigh(cov)
    if evals[-1] <= 1e-12 or evals[-1] < 1.05 * evals[0]:
        return 90.0  # no dominant axis
    axis = evecs[:, -1]
    # sign convention so the result does not flip with tiny pose changes: the larger component is > 0
    k = int(np.argmax(np.abs(axis)))
    if axis[k] < 0:
        axis = -axis
    view_deg = math.degrees(math.atan2(axis[1], axis[0])) + 90.0
    # MuJoCo's free camera looks along (cos az, sin az) in the horizontal plane
    return float((view_deg + 180.0) % 360.0 - 180.0)
