"""Social force human model (Helbing & Molnár 1995) with CrowdNav's parameters.

Each human relaxes toward its desired velocity with rate ``ki`` and is pushed away from every
other agent by ``a·exp((r_i + r_j − d) / b)`` along the line between them; the new velocity is
clipped to the human's preferred speed. CrowdNav divides by the distance to the goal, which is
singular at the goal; here the desired velocity is ``v_pref·(g − p) / max(|g − p|, 1)``, the same
shape as ORCA's preferred velocity, so humans slow down and stop at their goals.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def social_force_scene(pos, vel, goals, v_pref, radii, n_movers, a, b, ki, time_step, out):
    """New velocities of the first ``n_movers`` agents of one scene of M agents.

    pos, vel: (M, 2); goals: (n_movers, 2); v_pref: (n_movers,); radii: (M,) body radii;
    out: (n_movers, 2). Agents n_movers..M-1 (e.g. the robot) push but are not moved.
    """
    m = pos.shape[0]
    for i in range(n_movers):
        gx, gy = goals[i, 0] - pos[i, 0], goals[i, 1] - pos[i, 1]
        scale = v_pref[i] / max(np.sqrt(gx * gx + gy * gy), 1.0)
        fx = ki * (gx * scale - vel[i, 0])
        fy = ki * (gy * scale - vel[i, 1])
        for j in range(m):
            if j == i:
                continue
            dx, dy = pos[i, 0] - pos[j, 0], pos[i, 1] - pos[j, 1]
            dist = np.sqrt(dx * dx + dy * dy)
            if dist == 0.0:
                continue  # coincident agents: the push has no direction
            push = a * np.exp((radii[i] + radii[j] - dist) / b) / dist
            fx += push * dx
            fy += push * dy
        vx = vel[i, 0] + fx * time_step
        vy = vel[i, 1] + fy * time_step
        speed = np.sqrt(vx * vx + vy * vy)
        if speed > v_pref[i]:
            vx *= v_pref[i] / speed
            vy *= v_pref[i] / speed
        out[i, 0] = vx
        out[i, 1] = vy
