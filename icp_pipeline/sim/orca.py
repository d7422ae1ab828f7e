"""Batched ORCA (optimal reciprocal collision avoidance) with RVO2 semantics.

A float64 port of the RVO2 library's ``Agent::computeNewVelocity`` for agents without
obstacles: neighbour search (the ``max_neighbors`` nearest within ``neighbor_dist``, ties to
the lower index), one ORCA half-plane per neighbour (RVO2's branch for overlapping agents
included), the 2-D linear program inside the max-speed disc, and RVO2's third linear program
when the half-planes are infeasible. Every scene of a batch is independent.

The kernels are compiled with numba (``cache=True``); ``orca_scene`` is also called from other
compiled loops (crowd stepping, calibration rollouts).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

RVO_EPSILON = 1e-5  # RVO2's tolerance for parallel lines

# The linear programs return points as (x, y) tuples: an output array would be allocated per scene
# and array arguments of calls that stay calls cost atomic reference-count updates.


@njit(cache=True, inline="always", error_model="numpy")
def _det(ax, ay, bx, by):
    return ax * by - ay * bx


@njit(cache=True, error_model="numpy")
def _linear_program1(lp, ld, line_no, radius, opt_x, opt_y, direction_opt):
    """Optimise on line ``line_no`` subject to lines 0..line_no-1 and the disc.

    Returns (feasible, x, y); x, y are meaningless when infeasible.
    """
    px, py = lp[line_no, 0], lp[line_no, 1]
    dx, dy = ld[line_no, 0], ld[line_no, 1]
    dot = px * dx + py * dy
    discriminant = dot * dot + radius * radius - (px * px + py * py)
    if discriminant < 0.0:
        return False, 0.0, 0.0
    sqrt_disc = np.sqrt(discriminant)
    t_left = -dot - sqrt_disc
    t_right = -dot + sqrt_disc
    for i in range(line_no):
        denominator = _det(dx, dy, ld[i, 0], ld[i, 1])
        numerator = _det(ld[i, 0], ld[i, 1], px - lp[i, 0], py - lp[i, 1])
        if abs(denominator) <= RVO_EPSILON:
            if numerator < 0.0:
                return False, 0.0, 0.0
            continue
        t = numerator / denominator
        if denominator >= 0.0:
            t_right = min(t_right, t)
        else:
            t_left = max(t_left, t)
        if t_left > t_right:
            return False, 0.0, 0.0
    if direction_opt:
        t = t_right if opt_x * dx + opt_y * dy > 0.0 else t_left
    else:
        t = dx * (opt_x - px) + dy * (opt_y - py)
        t = min(max(t, t_left), t_right)
    return True, px + t * dx, py + t * dy


@njit(cache=True, error_model="numpy")
def _linear_program2(lp, ld, n_lines, radius, opt_x, opt_y, direction_opt):
    """Closest point to the optimisation velocity within all lines.

    Returns (index of the first failing line or n_lines, x, y), x, y the point before it failed.
    """
    if direction_opt:
        x, y = opt_x * radius, opt_y * radius
    elif opt_x * opt_x + opt_y * opt_y > radius * radius:
        norm = np.sqrt(opt_x * opt_x + opt_y * opt_y)
        x, y = opt_x / norm * radius, opt_y / norm * radius
    else:
        x, y = opt_x, opt_y
    for i in range(n_lines):
        if _det(ld[i, 0], ld[i, 1], lp[i, 0] - x, lp[i, 1] - y) > 0.0:
            feasible, new_x, new_y = _linear_program1(
                lp, ld, i, radius, opt_x, opt_y, direction_opt
            )
            if not feasible:
                return i, x, y
            x, y = new_x, new_y
    return n_lines, x, y


@njit(cache=True, error_model="numpy")
def _linear_program3(lp, ld, n_lines, begin_line, radius, x, y, proj_p, proj_d):
    """RVO2's fallback: minimise the maximum violation of the lines from ``begin_line`` on,
    starting from (x, y). Returns the new (x, y)."""
    distance = 0.0
    for i in range(begin_line, n_lines):
        dix, diy = ld[i, 0], ld[i, 1]
        if _det(dix, diy, lp[i, 0] - x, lp[i, 1] - y) > distance:
            n_proj = 0
            for j in range(i):
                djx, djy = ld[j, 0], ld[j, 1]
                determinant = _det(dix, diy, djx, djy)
                if abs(determinant) <= RVO_EPSILON:
                    if dix * djx + diy * djy > 0.0:
                        continue  # lines i and j point the same way
                    proj_p[n_proj, 0] = 0.5 * (lp[i, 0] + lp[j, 0])
                    proj_p[n_proj, 1] = 0.5 * (lp[i, 1] + lp[j, 1])
                else:
                    s = _det(djx, djy, lp[i, 0] - lp[j, 0], lp[i, 1] - lp[j, 1]) / determinant
                    proj_p[n_proj, 0] = lp[i, 0] + s * dix
                    proj_p[n_proj, 1] = lp[i, 1] + s * diy
                ex, ey = djx - dix, djy - diy
                norm = np.sqrt(ex * ex + ey * ey)
                proj_d[n_proj, 0] = ex / norm
                proj_d[n_proj, 1] = ey / norm
                n_proj += 1
            # RVO2 keeps the previous point when this program fails
            fail, new_x, new_y = _linear_program2(proj_p, proj_d, n_proj, radius, -diy, dix, True)
            if fail == n_proj:
                x, y = new_x, new_y
            distance = _det(dix, diy, lp[i, 0] - x, lp[i, 1] - y)
    return x, y


@njit(cache=True, error_model="numpy")
def orca_scene(
    pos,
    vel,
    pref,
    radii,
    max_speeds,
    time_step,
    neighbor_dist,
    max_neighbors,
    time_horizon,
    out,
    work,
    nbr_idx,
    nbr_dist,
    n_out,
):
    """New ORCA velocities of the first ``n_out`` agents of one scene of M agents (all of them
    react to all M), written into ``out[:n_out]``.

    pos, vel, pref, out: (M, 2); radii, max_speeds: (M,). ``work`` (4, M, 2) and ``nbr_idx``
    (M,) int64 / ``nbr_dist`` (M,) float64 are scratch buffers of at least M rows.
    """
    m = pos.shape[0]
    lp, ld, proj_p, proj_d = work[0], work[1], work[2], work[3]
    inv_th = 1.0 / time_horizon
    inv_dt = 1.0 / time_step
    for a in range(n_out):
        # Neighbours: insertion sort by squared distance, strict < keeps ties in index order.
        # RVO2 skips the search when max_neighbors is 0 (the insertion needs one slot).
        range_sq = neighbor_dist * neighbor_dist
        count = 0
        for b in range(m if max_neighbors > 0 else 0):
            if b == a:
                continue
            rx, ry = pos[a, 0] - pos[b, 0], pos[a, 1] - pos[b, 1]
            dist_sq = rx * rx + ry * ry
            if dist_sq < range_sq:
                if count < max_neighbors:
                    count += 1
                k = count - 1  # >= 0; "k > 0" lets the compiler drop negative-index handling
                while k > 0 and dist_sq < nbr_dist[k - 1]:
                    nbr_dist[k] = nbr_dist[k - 1]
                    nbr_idx[k] = nbr_idx[k - 1]
                    k -= 1
                nbr_dist[k] = dist_sq
                nbr_idx[k] = b
                if count == max_neighbors:
                    range_sq = nbr_dist[count - 1]
        # One ORCA half-plane per neighbour.
        vax, vay = vel[a, 0], vel[a, 1]
        for n in range(count):
            b = nbr_idx[n]
            rpx, rpy = pos[b, 0] - pos[a, 0], pos[b, 1] - pos[a, 1]
            rvx, rvy = vax - vel[b, 0], vay - vel[b, 1]
            dist_sq = rpx * rpx + rpy * rpy
            combined_radius = radii[a] + radii[b]
            combined_radius_sq = combined_radius * combined_radius
            if dist_sq > combined_radius_sq:
                wx, wy = rvx - inv_th * rpx, rvy - inv_th * rpy
                w_length_sq = wx * wx + wy * wy
                dot1 = wx * rpx + wy * rpy
                if dot1 < 0.0 and dot1 * dot1 > combined_radius_sq * w_length_sq:
                    # Project on the cut-off circle.
                    w_length = np.sqrt(w_length_sq)
                    ux_, uy_ = wx / w_length, wy / w_length
                    dx, dy = uy_, -ux_
                    scale = combined_radius * inv_th - w_length
                    ux, uy = scale * ux_, scale * uy_
                else:
                    # Project on the legs.
                    leg = np.sqrt(dist_sq - combined_radius_sq)
                    if _det(rpx, rpy, wx, wy) > 0.0:
                        dx = (rpx * leg - rpy * combined_radius) / dist_sq
                        dy = (rpx * combined_radius + rpy * leg) / dist_sq
                    else:
                        dx = -(rpx * leg + rpy * combined_radius) / dist_sq
                        dy = -(-rpx * combined_radius + rpy * leg) / dist_sq
                    dot2 = rvx * dx + rvy * dy
                    ux, uy = dot2 * dx - rvx, dot2 * dy - rvy
            else:
                # Overlapping agents: resolve within one time step.
                wx, wy = rvx - inv_dt * rpx, rvy - inv_dt * rpy
                w_length = np.sqrt(wx * wx + wy * wy)
                ux_, uy_ = wx / w_length, wy / w_length
                dx, dy = uy_, -ux_
                scale = combined_radius * inv_dt - w_length
                ux, uy = scale * ux_, scale * uy_
            lp[n, 0] = vax + 0.5 * ux
            lp[n, 1] = vay + 0.5 * uy
            ld[n, 0] = dx
            ld[n, 1] = dy
        line_fail, x, y = _linear_program2(
            lp, ld, count, max_speeds[a], pref[a, 0], pref[a, 1], False
        )
        if line_fail < count:
            x, y = _linear_program3(lp, ld, count, line_fail, max_speeds[a], x, y, proj_p, proj_d)
        out[a, 0] = x
        out[a, 1] = y


_ARGUMENTS = ("positions", "velocities", "pref_velocities", "radii", "max_speeds")


@njit(cache=True, error_model="numpy")
def _invalid_argument(pos, vel, pref, radii, max_speeds):
    """Index in _ARGUMENTS of the first array with a non-finite (or negative) value, else -1."""
    for k, arr in enumerate((pos, vel, pref)):
        for v in arr.ravel():
            if not np.isfinite(v):
                return k
    for k, arr in enumerate((radii, max_speeds)):
        for v in arr.ravel():
            if not (np.isfinite(v) and v >= 0.0):
                return 3 + k
    return -1


@njit(cache=True, error_model="numpy")
def _orca_batch(
    pos, vel, pref, radii, max_speeds, time_step, neighbor_dist, max_neighbors, time_horizon, out
):
    """Validate, then orca_scene over a batch: pos, vel, pref, out (B, M, 2); radii, max_speeds
    (B, M). Returns _invalid_argument's code; ``out`` is filled only when it is -1."""
    bad = _invalid_argument(pos, vel, pref, radii, max_speeds)
    if bad >= 0:
        return bad
    m = pos.shape[1]
    work = np.empty((4, max(m, 1), 2))
    nbr_idx = np.empty(max(m, 1), dtype=np.int64)
    nbr_dist = np.empty(max(m, 1))
    for s in range(pos.shape[0]):
        orca_scene(
            pos[s],
            vel[s],
            pref[s],
            radii[s],
            max_speeds[s],
            time_step,
            neighbor_dist,
            max_neighbors,
            time_horizon,
            out[s],
            work,
            nbr_idx,
            nbr_dist,
            m,
        )
    return -1


def orca_velocities(
    positions,
    velocities,
    pref_velocities,
    radii,
    max_speeds,
    *,
    time_step: float,
    neighbor_dist: float,
    max_neighbors: int,
    time_horizon: float,
) -> np.ndarray:
    """New ORCA velocities of every agent, RVO2 semantics, for any number of batch dimensions.

    Parameters
    ----------
    positions, velocities, pref_velocities : (..., M, 2) float64, finite
    radii, max_speeds : (..., M) float64, finite and non-negative (ORCA radius, speed limit)
    time_step, neighbor_dist, time_horizon : positive floats
    max_neighbors : int >= 0, how many nearest neighbours each agent avoids

    Returns
    -------
    (..., M, 2) float64 velocities for the next step.

    Raises
    ------
    ValueError naming the argument on a wrong shape, a non-finite or a negative value.
    """
    arrays = [
        a
        if type(a) is np.ndarray and a.dtype == np.float64 and a.flags.c_contiguous
        else np.ascontiguousarray(a, dtype=np.float64)
        for a in (positions, velocities, pref_velocities, radii, max_speeds)
    ]
    shape = arrays[0].shape
    if len(shape) < 2 or shape[-1] != 2:
        raise ValueError(f"positions: expected shape (..., M, 2), got {shape}")
    for k, arr in enumerate(arrays[1:], start=1):
        want = shape if k < 3 else shape[:-1]
        if arr.shape != want:
            raise ValueError(
                f"{_ARGUMENTS[k]}: expected shape {want} like positions, got {arr.shape}"
            )
    for name, v in (
        ("time_step", time_step),
        ("neighbor_dist", neighbor_dist),
        ("time_horizon", time_horizon),
    ):
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"{name}: must be a positive finite number, got {v}")
    if int(max_neighbors) != max_neighbors or max_neighbors < 0:
        raise ValueError(f"max_neighbors: must be a non-negative integer, got {max_neighbors}")

    if len(shape) != 3:  # one batch axis for the kernel
        m = shape[-2]
        batch = math.prod(shape[:-2])
        arrays = [a.reshape((batch, m, 2) if k < 3 else (batch, m)) for k, a in enumerate(arrays)]
    out = np.empty(arrays[0].shape)
    bad = _orca_batch(
        *arrays, float(time_step), float(neighbor_dist), int(max_neighbors), float(time_horizon),
        out,
    )  # fmt: skip
    if bad >= 0:
        what = "finite and non-negative" if bad >= 3 else "finite"
        raise ValueError(f"{_ARGUMENTS[bad]}: all values must be {what}")
    return out if len(shape) == 3 else out.reshape(shape)
