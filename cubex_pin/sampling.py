"""Seeded random states for cross-checks (tests and `cubex verify` share them)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from .params import CubeParams

#: Casing rates are drawn up to this magnitude (rad/s): far beyond balancing (< 1 rad/s)
#: and a fall (~5 rad/s at impact), so that the quadratic rate terms are exercised.
CASING_RATE_MAX = 10.0


@dataclass(frozen=True)
class CornerState:
    """One corner-model state in the thesis' variables."""

    R: np.ndarray            # R_B^A
    omega_c: np.ndarray      # rad/s, body frame
    omega_w: np.ndarray      # rad/s, absolute wheel spin, Table 4.2 sign
    torque: np.ndarray       # N m, motor torques
    wheel_angles: np.ndarray  # rad, relative (irrelevant to the dynamics, sampled anyway)

    @property
    def u(self) -> np.ndarray:
        return np.concatenate([self.omega_c, self.omega_w])


def corner_states(params: CubeParams, n: int, seed: int = 0,
                  min_sin_theta: float = 0.0) -> list[CornerState]:
    """n random states: uniform orientations, casing rates in a 10 rad/s ball, wheel
    speeds uniform up to the no-load speed, torques up to k_t i_max.

    ``min_sin_theta`` rejects orientations near the ZXZ singularity (for the
    Euler-angle form (4.58)).
    """
    rng = np.random.default_rng(seed)
    states: list[CornerState] = []
    t_max = params.k_t * params.i_max
    while len(states) < n:
        R = Rotation.random(random_state=rng).as_matrix()
        if min_sin_theta > 0.0:
            theta = Rotation.from_matrix(R).as_euler("ZXZ")[1]
            if abs(np.sin(theta)) < min_sin_theta:
                continue
        direction = rng.normal(size=3)
        omega_c = direction / np.linalg.norm(direction) * CASING_RATE_MAX * rng.uniform() ** (1 / 3)
        omega_w = rng.uniform(-params.omega_noload, params.omega_noload, 3)
        torque = rng.uniform(-t_max, t_max, 3)
        states.append(CornerState(R, omega_c, omega_w, torque, rng.uniform(-np.pi, np.pi, 3)))
    return states


@dataclass(frozen=True)
class EdgeState:
    theta: float
    theta_dot: float
    omega_w: float
    torque: float


def edge_states(params: CubeParams, n: int, seed: int = 0) -> list[EdgeState]:
    """n random edge states: theta over the whole circle, rates up to 10 rad/s,
    wheel speeds up to no-load, torques up to k_t i_max."""
    rng = np.random.default_rng(seed)
    t_max = params.k_t * params.i_max
    return [EdgeState(float(rng.uniform(-np.pi, np.pi)),
                      float(rng.uniform(-CASING_RATE_MAX, CASING_RATE_MAX)),
                      float(rng.uniform(-params.omega_noload, params.omega_noload)),
                      float(rng.uniform(-t_max, t_max))) for _ in range(n)]
