"""Smooth random camera paths for the synthetic rig.

World frame of a generated sequence: ``x`` right, ``y`` down, ``z`` forward at
the start (the first camera looks along ``+z`` from about the origin). The
floor is below the camera (larger ``y``). A path is a forward walk/drive: the
heading (yaw about the world ``y`` axis) turns at a smoothly varying rate, the
speed varies smoothly and may drop to zero for a while (a stop), and hand-held
jitter (small 1-3 Hz sinusoids) is added to position and orientation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["MotionStyle", "sample_trajectory", "yaw_pitch_roll_matrix"]


@dataclass(frozen=True)
class MotionStyle:
    """How a path moves.

    Attributes:
        speed_mps: mean forward speed, metres per second.
        turn_rate_dps: typical heading rate, degrees per second.
        jitter_m: hand-held position jitter amplitude, metres.
        jitter_deg: hand-held rotation jitter amplitude, degrees.
        stop_prob: probability that the path contains one stop.
    """

    speed_mps: float = 0.5
    turn_rate_dps: float = 5.0
    jitter_m: float = 0.003
    jitter_deg: float = 0.2
    stop_prob: float = 0.0


def yaw_pitch_roll_matrix(yaw: np.ndarray, pitch: np.ndarray, roll: np.ndarray) -> np.ndarray:
    """Camera-to-world rotations ``R_yaw(y) @ R_pitch(x) @ R_roll(z)``.

    Args:
        yaw, pitch, roll: ``[N]`` radians; yaw about world ``y`` (down), pitch
            about camera ``x``, roll about camera ``z``. Zero gives the identity
            (camera axes = world axes).
    Returns:
        ``[N, 3, 3]`` float64.
    """
    cy, sy = np.cos(yaw), np.sin(yaw)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cr, sr = np.cos(roll), np.sin(roll)
    o, z = np.ones_like(yaw), np.zeros_like(yaw)
    Ry = np.stack([np.stack([cy, z, sy], -1), np.stack([z, o, z], -1), np.stack([-sy, z, cy], -1)], -2)
    Rx = np.stack([np.stack([o, z, z], -1), np.stack([z, cp, -sp], -1), np.stack([z, sp, cp], -1)], -2)
    Rz = np.stack([np.stack([cr, -sr, z], -1), np.stack([sr, cr, z], -1), np.stack([z, z, o], -1)], -2)
    return Ry @ Rx @ Rz


def _smooth_signal(rng: np.random.Generator, t: np.ndarray, f_lo: float, f_hi: float, terms: int = 3) -> np.ndarray:
    """Sum of random sinusoids with frequencies in ``[f_lo, f_hi]`` Hz, RMS about 1."""
    out = np.zeros_like(t)
    for _ in range(terms):
        f = rng.uniform(f_lo, f_hi)
        out += math.sqrt(2.0 / terms) * np.sin(2 * math.pi * f * t + rng.uniform(0, 2 * math.pi))
    return out


def sample_trajectory(
    rng: np.random.Generator, n_frames: int, fps: float, style: MotionStyle, substeps: int = 8
) -> np.ndarray:
    """A smooth random path of the left camera.

    Args:
        rng: the sequence's random generator (consumed deterministically).
        n_frames: number of frames ``N`` (>= 1).
        fps: frames per second (timestamps are ``i / fps``).
        style: speeds, turn rate, jitter and stops.
        substeps: integration steps per frame for the position.
    Returns:
        ``[N, 4, 4]`` float64 ``T_world_cam`` (camera ``x`` right, ``y`` down, ``z`` forward).
    """
    if n_frames < 1 or fps <= 0:
        raise ValueError(f"sample_trajectory: need n_frames >= 1 and fps > 0, got {n_frames}, {fps}")
    duration = (n_frames - 1) / fps
    fine = np.linspace(0.0, duration, (n_frames - 1) * substeps + 1)
    speed = style.speed_mps * np.clip(1.0 + 0.3 * _smooth_signal(rng, fine, 0.05, 0.3), 0.2, None)
    if rng.uniform() < style.stop_prob and duration > 0:
        # one stop: speed ramps down with a cosine, rests, ramps up again
        t0 = rng.uniform(0.15, 0.6) * duration
        ramp, rest = 0.15 * duration, rng.uniform(0.1, 0.25) * duration
        x = np.clip((fine - t0) / ramp, 0, 1) - np.clip((fine - t0 - ramp - rest) / ramp, 0, 1)
        speed = speed * (0.5 + 0.5 * np.cos(math.pi * x))
    yaw_rate = math.radians(style.turn_rate_dps) * _smooth_signal(rng, fine, 0.02, 0.2)
    dt = np.diff(fine, prepend=0.0)
    yaw = rng.uniform(-0.2, 0.2) + np.cumsum(yaw_rate * dt)
    step = speed * dt
    pos = np.zeros((fine.size, 3))
    pos[:, 0] = np.cumsum(step * np.sin(yaw))
    pos[:, 2] = np.cumsum(step * np.cos(yaw))
    pos[:, 1] = 0.03 * _smooth_signal(rng, fine, 0.05, 0.2)  # slow height drift
    pitch = math.radians(3.0) * _smooth_signal(rng, fine, 0.02, 0.15) + rng.uniform(-0.05, 0.05)
    roll = math.radians(1.5) * _smooth_signal(rng, fine, 0.02, 0.15)
    jd = math.radians(style.jitter_deg)
    pitch = pitch + jd * _smooth_signal(rng, fine, 1.0, 3.0)
    roll = roll + jd * _smooth_signal(rng, fine, 1.0, 3.0)
    yaw = yaw + jd * _smooth_signal(rng, fine, 1.0, 3.0)
    for axis in range(3):
        pos[:, axis] += style.jitter_m * _smooth_signal(rng, fine, 1.0, 3.0)
    idx = np.arange(n_frames) * substeps
    T = np.tile(np.eye(4), (n_frames, 1, 1))
    T[:, :3, :3] = yaw_pitch_roll_matrix(yaw[idx], pitch[idx], roll[idx])
    T[:, :3, 3] = pos[idx]
    return T
