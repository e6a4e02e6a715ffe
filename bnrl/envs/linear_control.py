"""A linear control task with an unknown gain (Sec 3.4's "unknown environmental parameters"): a DC servo motor.

The plant is a voltage-driven DC motor holding a shaft angle. State ``x = [theta, omega]``: the angle error
(rad) and the angular velocity (rad/s); control ``u``: the armature voltage (V). In continuous time,

    d theta / dt = omega,    d omega / dt = (k u - omega) / tau,

with the motor's gain ``k`` (steady-state speed per volt, rad/s/V) and time constant ``tau`` (s). Sampled by
zero-order hold every ``dt`` seconds (:func:`motor_matrices`) this is the linear-Gaussian system

    x_{t+1} = A x_t + B u_t + w_t,    w_t ~ N(0, diag(noise_std^2)),

where ``w`` is a load-torque disturbance plus sensor jitter. True parameters (:data:`TRUE_GAIN`,
:data:`TRUE_TIME_CONSTANT`, :data:`NOISE_STD`, ``dt = 0.1``): ``k = 2``, ``tau = 0.5``, noise sd ``(0.01, 0.1)``.
The agents do not know ``A`` or ``B``; they know the cost and that the plant is linear.

**The prior over them** (:func:`motor_prior`): the data sheet's nominal motor, ``k0 = 1`` (half the true gain)
and ``tau0 = 0.4``, discretised the same way, is the prior mean of every row ``[A_i, B_i]``; each coefficient
has prior sd :data:`PRIOR_WEIGHT_SD` at the nominal noise level, and each row's noise variance is
inverse-gamma with shape 2 centred on the nominal noise. The true rows lie well inside one prior sd, and the
prior also admits the gain's sign flipped (a miswired motor), which an early Thompson draw may try.

**Cost**, per episode of ``horizon`` steps (reward = -cost, so a return is a negative number):

    sum_{t<H} (x_t' Q x_t + u_t' R u_t) + x_H' P* x_H,    Q = diag(1, 0.01), R = 0.01,

where ``P*`` solves the true plant's discrete algebraic Riccati equation. The terminal term is the
infinite-horizon cost-to-go, chosen so that the stationary LQR gain ``K*`` is *exactly* optimal for every
episode (the finite-horizon Riccati recursion started at ``P*`` stays at ``P*``): the oracle is the exact
optimum, with expected value :meth:`DCMotorEnv.optimal_value` ``= tr(P* S0) + H tr(P* W)``.

Each episode starts at ``x0 ~ N(0, diag(0.5^2, 0.1^2))`` (``options={"state": x}`` sets it instead). The
voltage is clipped to ``[-u_max, u_max]`` (12 V); ``info["u"]`` is the voltage applied, ``info["clipped"]``
says whether clipping happened. The environment draws exactly two normals per reset and per step from its
own seeded RNG, whatever the actions: two agents run with the same seed see the same starts and the same
disturbances (common random numbers), which is how bnrl measures regret against the oracle.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import scipy.linalg
import scipy.signal

from bnrl.checks import check_int, check_number
from bnrl.errors import ConfigError, DataError

__all__ = ["DT", "NOISE_STD", "NOMINAL_GAIN", "NOMINAL_TIME_CONSTANT", "PRIOR_WEIGHT_SD", "TRUE_GAIN",
           "TRUE_TIME_CONSTANT", "DCMotorEnv", "motor_gain", "motor_matrices", "motor_prior"]

#: Sampling period (s).
DT = 0.1
#: The true motor: speed gain (rad/s per V) and time constant (s).
TRUE_GAIN, TRUE_TIME_CONSTANT = 2.0, 0.5
#: The data sheet's nominal motor: the prior mean.
NOMINAL_GAIN, NOMINAL_TIME_CONSTANT = 1.0, 0.4
#: Per-step disturbance sd of (theta, omega).
NOISE_STD = (0.01, 0.1)
#: Prior sd of every coefficient of [A_i, B_i] when the noise is at its nominal level.
PRIOR_WEIGHT_SD = 0.5
#: Initial-state sd of (theta, omega).
START_STD = (0.5, 0.1)
#: Cost weights.
Q_DIAG, R_DIAG = (1.0, 0.01), (0.01,)


def _positive(name: str, value) -> float:
    return check_number(name, value, above=0)


def motor_matrices(gain: float = TRUE_GAIN, time_constant: float = TRUE_TIME_CONSTANT,
                   dt: float = DT) -> tuple[np.ndarray, np.ndarray]:
    """The motor's discrete-time ``(A [2, 2], B [2, 1])`` by zero-order hold (``scipy.signal.cont2discrete``)."""
    if check_number("gain", gain) == 0:
        raise ConfigError("gain must be non-zero (a motor that does not respond to its voltage), got 0")
    tau, dt = _positive("time_constant", time_constant), _positive("dt", dt)
    ac = np.array([[0.0, 1.0], [0.0, -1.0 / tau]])
    bc = np.array([[0.0], [gain / tau]])
    a, b, *_ = scipy.signal.cont2discrete((ac, bc, np.eye(2), np.zeros((2, 1))), dt, method="zoh")
    return np.asarray(a, dtype=float), np.asarray(b, dtype=float)


def motor_gain(A, B):
    """The motor gain ``k`` that a discrete model ``(A, B)`` implies: ``B[1, 0] / (1 - A[1, 1])`` (zero-order
    hold gives ``A[1, 1] = exp(-dt / tau)`` and ``B[1, 0] = k (1 - exp(-dt / tau))``). Batched over leading dims."""
    A, B = np.asarray(A, dtype=float), np.asarray(B, dtype=float)
    return B[..., 1, 0] / (1.0 - A[..., 1, 1])


def motor_prior(weight_sd: float = PRIOR_WEIGHT_SD) -> dict:
    """The agents' prior over the motor, as keyword arguments of
    :class:`bnrl.models.linear_dynamics.LinearGaussianDynamics`.

    Row ``i`` of ``[A | B]``: ``w_i | s2_i ~ N([A0_i, B0_i], s2_i scale_i^2 I)``, ``s2_i ~ InvGamma(2, sd_i^2)``
    with ``(A0, B0)`` the nominal motor, ``sd_i`` the nominal noise sd (so ``E[s2_i] = sd_i^2``) and
    ``scale_i = weight_sd / sd_i``: at the nominal noise each coefficient has prior sd ``weight_sd``.
    """
    weight_sd = _positive("weight_sd", weight_sd)
    a0, b0 = motor_matrices(NOMINAL_GAIN, NOMINAL_TIME_CONSTANT)
    sd = np.asarray(NOISE_STD)
    return {"prior_mean": np.hstack([a0, b0]), "prior_scale": weight_sd / sd, "prior_a": 2.0, "prior_b": sd**2}


class DCMotorEnv(gym.Env):
    """The DC servo motor of this module's docstring as a Gymnasium environment (continuous voltage).

    The true ``A``, ``B`` and the cost ``Q``, ``R`` are attributes: the oracle and the tests read ``A``/``B``,
    the learning agents read only ``Q``, ``R``, ``u_max`` and ``horizon``.
    """

    metadata = {"render_modes": []}

    def __init__(self, horizon: int = 50, gain: float = TRUE_GAIN, time_constant: float = TRUE_TIME_CONSTANT,
                 noise_std=NOISE_STD, u_max: float = 12.0, dt: float = DT, render_mode: str | None = None):
        check_int("horizon", horizon, minimum=1, hint="it counts the steps per episode")
        if render_mode is not None:
            raise ConfigError(f"DCMotorEnv has no render modes, got render_mode={render_mode!r}")
        noise = np.asarray(noise_std, dtype=float) if np.ndim(noise_std) == 1 else np.array([np.nan])
        if noise.shape != (2,) or not np.all(np.isfinite(noise) & (noise > 0)):
            raise ConfigError(f"noise_std must be two finite numbers > 0 (theta, omega), got {noise_std!r}")
        self.horizon, self.u_max, self.dt = int(horizon), _positive("u_max", u_max), _positive("dt", dt)
        self.gain, self.time_constant, self.noise_std = float(gain), float(time_constant), noise
        self.A, self.B = motor_matrices(gain, time_constant, dt)
        self.Q, self.R = np.diag(Q_DIAG), np.diag(R_DIAG)
        self.W, self.S0 = np.diag(noise**2), np.diag(np.asarray(START_STD) ** 2)
        self.P_star = scipy.linalg.solve_discrete_are(self.A, self.B, self.Q, self.R)
        self.render_mode = None
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(2,), dtype=np.float64)
        self.action_space = gym.spaces.Box(-self.u_max, self.u_max, shape=(1,), dtype=np.float64)
        self._x = np.zeros(2)
        self._t = 0

    def params(self) -> dict:
        """The settings that define the task (checkpoints compare them)."""
        return {"horizon": self.horizon, "gain": self.gain, "time_constant": self.time_constant,
                "noise_std": self.noise_std.tolist(), "u_max": self.u_max, "dt": self.dt}

    def optimal_value(self) -> float:
        """The exact optimal expected cost of one episode, ``tr(P* S0) + H tr(P* W)`` (a cost: >= 0)."""
        return float(np.trace(self.P_star @ self.S0) + self.horizon * np.trace(self.P_star @ self.W))

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        start = self.np_random.normal(0.0, START_STD)  # drawn even when options set the state: same stream
        if options and "state" in options:
            start = np.asarray(options["state"], dtype=float)
            if start.shape != (2,) or not np.all(np.isfinite(start)):
                raise DataError(f"options['state'] must be two finite numbers (theta, omega), got {options['state']!r}")
        self._x, self._t = start.astype(np.float64), 0
        return self._x.copy(), {}

    def step(self, action):
        u = np.asarray(action, dtype=float).reshape(-1) if np.size(action) == 1 else np.array([np.nan, np.nan])
        if u.shape != (1,):
            raise DataError(f"action must be one voltage (shape (1,)), got {np.shape(action)}")
        if not np.isfinite(u[0]):
            raise DataError(f"action must be a finite voltage, got {action!r}")
        applied = np.clip(u, -self.u_max, self.u_max)
        x = self._x
        cost = float(x @ self.Q @ x + applied @ self.R @ applied)
        self._x = self.A @ x + self.B @ applied + self.np_random.normal(0.0, self.noise_std)
        self._t += 1
        truncated = self._t >= self.horizon
        if truncated:
            cost += float(self._x @ self.P_star @ self._x)
        info = {"u": applied.copy(), "clipped": bool(applied[0] != u[0]), "cost": cost}
        return self._x.copy(), -cost, False, truncated, info
