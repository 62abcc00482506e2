"""The plant's departures from the controllers' model (``plant:`` in a scenario): actuation delay,
the torque's first-order lag, joint friction the model does not know, sensor noise and encoder
quantisation.

Pure numpy, no simulator: the runner passes what the controller commands through ``command`` (the
delay), the drive's torque through ``torque`` (the lag), adds ``friction`` (viscous) to the torque the
simulator applies (outside the actuator's limits: friction is not an actuator), sets ``coulomb`` as
the simulator's joint friction (solved with the step, stiction included), and hands the
controller ``measure``'s noisy state while recording the true one. With every setting off each call
returns its input unchanged (the same objects), so a scenario without ``plant:`` runs bit for bit as
before.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from hmpc_cli.config import PlantConfig

NOISE_BLOCK = 1024  # ticks of sensor noise drawn at once (``Plant.measure``)


def _per_joint(value: float | list[float], n: int) -> np.ndarray:
    return np.full(n, float(value)) if np.isscalar(value) else np.asarray(value, dtype=float)


class Plant:
    def __init__(self, config: PlantConfig, n: int, dt_s: float, loop_delay_steps: int = 0) -> None:
        self.config = config
        self.n = n
        self.delay = loop_delay_steps + config.actuation_delay_steps  # the robot's known delay, and the unknown
        self._queue: deque = deque()
        f = config.torque_bandwidth_hz
        self.alpha = None if f is None else 1.0 - float(np.exp(-2.0 * np.pi * f * dt_s))  # per tick
        self._lagged: np.ndarray | None = None
        self.damping = _per_joint(config.damping_nm_s_rad, n)
        self.viscous = bool(self.damping.any())  # (once: ``any`` costs 1.4 µs a tick)
        self.coulomb = _per_joint(config.friction_nm, n)
        self.has_friction = bool(self.damping.any() or self.coulomb.any())
        self.sigma_q = _per_joint(config.sensor_noise.q_rad, n)
        self.sigma_dq = _per_joint(config.sensor_noise.dq_rad_s, n)
        self.resolution = _per_joint(config.sensor_noise.encoder_resolution_rad, n)
        self.quantised = bool(self.resolution.any())
        self._steps = np.where(self.resolution > 0, self.resolution, 1.0)  # joints without a step: untouched
        self.noisy = bool(self.sigma_q.any() or self.sigma_dq.any())
        self.rng = np.random.default_rng(config.seed)
        self._noise = np.empty((0, 2, n))  # drawn ahead, NOISE_BLOCK ticks at a time
        self._noise_next = 0

    @property
    def ideal(self) -> bool:
        return not (self.delay or self.alpha is not None or self.has_friction or self.noisy or self.quantised)

    def command(self, command):
        """The command that reaches the drive this tick: the one computed ``delay`` ticks ago (the
        first one for the ticks before it existed)."""
        if not self.delay:
            return command
        if not self._queue:
            self._queue.extend([command] * self.delay)
        self._queue.append(command)
        return self._queue.popleft()

    def torque(self, tau: np.ndarray) -> np.ndarray:
        """The drive's torque after the current loop's first-order lag (starting at the first torque)."""
        if self.alpha is None:
            return tau
        if self._lagged is None:
            self._lagged = np.array(tau, dtype=float)
        else:
            self._lagged = self._lagged + self.alpha * (tau - self._lagged)
        return self._lagged

    def friction(self, dq: np.ndarray) -> np.ndarray | None:
        """The viscous joint friction torque at the true velocity dq (None without). The Coulomb part
        (``coulomb``) is the simulator's, solved implicitly with the step (``Simulator.set_joint_friction``)."""
        if not self.viscous:
            return None
        return -self.damping * dq

    def measure(self, q: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """What the encoders report: the true state plus seeded white noise, the position then rounded
        to the encoder's step (joints whose step is 0 are not rounded)."""
        if self.noisy:
            # n positions' then n velocities' draws a tick, drawn ahead NOISE_BLOCK ticks at a time: the
            # same stream as two draws per tick (a Generator's values do not depend on how its draws
            # are split), two calls of ~2 µs a tick fewer
            if self._noise_next == len(self._noise):
                self._noise = self.rng.standard_normal((NOISE_BLOCK, 2, self.n))
                self._noise_next = 0
            e = self._noise[self._noise_next]
            self._noise_next += 1
            q = q + self.sigma_q * e[0]
            dq = dq + self.sigma_dq * e[1]
        if self.quantised:
            q = np.where(self.resolution > 0, np.round(q / self._steps) * self._steps, q)
        return q, dq
