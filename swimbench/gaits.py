"""Periodic gaits: Fourier series in the joint angles, the BFG gait, and the gait policy.

A Fourier gait with N harmonics is

    alpha_i(t) = c_i0 + sum_{k=1..N} (a_ik cos(k omega t) + b_ik sin(k omega t)),

angles in rad, t in s, omega in rad/s. A gait *policy* plays it in the environment by outputting the
secant velocity a_k = (alpha(t_{k+1}) - alpha(t_k)) / dt at step k, so the environment tracks the
gait exactly at every step.

JSON form (what ``swimbench optimise`` and ``swimbench gait`` write, what ``swimbench evaluate``
and BGPS read; ``docs/gaits.md`` has examples)::

    {"type": "fourier", "omega": 1.0, "a": [[0.6], [0.32]], "b": [[0], [-0.5]], "name": "mine"}

``a`` and ``b`` hold one list of N numbers per joint. ``c0`` may be given, or left out: it is then
chosen so that alpha(0) = alpha0, the protocol's start (:func:`offsets_for`). A gait object has
only the keys ``type``, ``name``, ``omega``, ``c0``, ``a`` and ``b`` (any other is refused, so a
misspelt key is not silently ignored); a result file may hold it under a ``"gait"`` key beside
its results, as the optimiser's do.

A gait file is scored, or used as a BGPS baseline, only if the environment plays it as written
(:func:`load_gait`, :func:`check_playable`): it starts at the protocol's alpha0 (a gait policy
outputs velocities from that fixed start, so an offset c0 that moves alpha(0) would be silently
shifted away) and stays within the joint and speed limits at every step (else the environment's
clips would turn it into some other policy). Anything else is refused with one line that names the
file, the quantity, how far over and when.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from swimbench.checks import is_int
from swimbench.io import read_user_json, write_json
from swimbench.protocol import (ALPHA_MAX, BFG_AMPLITUDE, BFG_LAG, BFG_OMEGA, DT, EPISODE_STEPS,
                                LINKS, V_MAX, alpha0_for)

#: The most harmonics a gait of the benchmark has (the optimiser's and the configs' bound).
MAX_HARMONICS = 10


@dataclass(frozen=True)
class FourierGait:
    """A periodic joint trajectory as a truncated Fourier series.

    :param c0: offsets c_i0, shape (n_joints,), rad.
    :param a: cosine coefficients a_ik, shape (n_joints, N), rad.
    :param b: sine coefficients b_ik, shape (n_joints, N), rad.
    :param omega: fundamental frequency, rad/s (period 2 pi / omega).
    :param name: a label for tables and plots.
    """

    c0: np.ndarray
    a: np.ndarray
    b: np.ndarray
    omega: float
    name: str = "gait"

    def __post_init__(self):
        c0 = np.atleast_1d(np.asarray(self.c0, dtype=float))
        if c0.ndim != 1:
            raise ValueError(f"gait offsets c0 must be one number per joint, got shape {c0.shape}")
        arrays = {name: np.asarray(getattr(self, name), dtype=float) for name in ("a", "b")}
        for name, x in arrays.items():
            if x.size == 0 or x.size % len(c0):
                raise ValueError(f"gait coefficients {name} ({x.size} numbers) do not fit the "
                                 f"{len(c0)} joints of c0")
        a, b = (x.reshape(len(c0), -1) for x in arrays.values())
        if a.shape != b.shape:
            raise ValueError(f"gait coefficients a {a.shape} and b {b.shape} differ in shape")
        if not (np.all(np.isfinite(c0)) and np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
            raise ValueError("gait coefficients must be finite")
        omega = float(self.omega)
        if not math.isfinite(omega) or omega <= 0:
            raise ValueError(f"gait frequency omega must be positive and finite, got {self.omega!r}")
        object.__setattr__(self, "c0", c0)
        object.__setattr__(self, "a", a)
        object.__setattr__(self, "b", b)
        object.__setattr__(self, "omega", omega)

    @property
    def harmonics(self) -> int:
        return self.a.shape[1]

    @property
    def n_joints(self) -> int:
        return len(self.c0)

    @property
    def period(self) -> float:
        return 2 * math.pi / self.omega

    def __call__(self, t) -> np.ndarray:
        """alpha(t): scalar t -> (n_joints,); array t of shape S -> S + (n_joints,)."""
        t = np.asarray(t, dtype=float)
        k = np.arange(1, self.harmonics + 1)
        phase = self.omega * t[..., None] * k  # S + (N,)
        return self.c0 + np.cos(phase) @ self.a.T + np.sin(phase) @ self.b.T

    def velocity(self, t) -> np.ndarray:
        """d alpha / dt (rad/s): scalar t -> (n_joints,); array t of shape S -> S + (n_joints,)."""
        t = np.asarray(t, dtype=float)
        k = np.arange(1, self.harmonics + 1)
        phase = self.omega * t[..., None] * k
        rate = self.omega * k
        return (-np.sin(phase) * rate) @ self.a.T + (np.cos(phase) * rate) @ self.b.T

    def to_dict(self) -> dict:
        return {"type": "fourier", "name": self.name, "omega": self.omega, "c0": self.c0.tolist(),
                "a": self.a.tolist(), "b": self.b.tolist()}

    @classmethod
    def from_dict(cls, data) -> "FourierGait":
        """Inverse of :meth:`to_dict`; also accepts ``{"gait": {...}, ...}`` and a gait without
        ``c0`` (chosen so that alpha(0) = alpha0, :func:`offsets_for`). Raises ValueError with
        one line naming the key at fault."""
        if isinstance(data, dict) and "gait" in data and isinstance(data["gait"], dict):
            data = data["gait"]
        if not isinstance(data, dict) or data.get("type") != "fourier":
            raise ValueError('not a gait: expected a JSON object with "type": "fourier"')
        unknown = [k for k in data if k not in GAIT_KEYS]
        if unknown:
            raise ValueError(f"unknown key {unknown[0]!r} (a gait has the keys "
                             f"{', '.join(GAIT_KEYS)})")
        missing = [k for k in ("omega", "a", "b") if k not in data]
        if missing:
            raise ValueError(f"not a gait: missing key {missing[0]!r}")
        coefficients = {k: _rows(data[k], k) for k in ("a", "b")}
        try:
            c0 = data["c0"] if "c0" in data else offsets_for(coefficients["a"])
            return cls(c0=c0, a=coefficients["a"], b=coefficients["b"], omega=data["omega"],
                       name=str(data.get("name", "gait")))
        except (TypeError, ValueError) as err:
            raise ValueError(f"not a gait: {err}") from None

    def save(self, path) -> None:
        write_json(path, self.to_dict())

    @classmethod
    def from_phases(cls, amplitude, phase, omega: float = 1.0,
                    name: str = "gait") -> "FourierGait":
        """The one-harmonic gait alpha_i(t) = c_i0 + A_i cos(omega t + phi_i), amplitudes A in
        rad, phases phi in rad, with c0 chosen so that alpha(0) = alpha0 (BFG is A = (0.6, 0.6),
        phi = (0, 1), omega = 1)."""
        amplitude = np.asarray(amplitude, dtype=float)
        phase = np.asarray(phase, dtype=float)
        if amplitude.shape != phase.shape or amplitude.ndim != 1:
            raise ValueError(f"one amplitude and one phase per joint, got {amplitude.size} "
                             f"amplitude(s) and {phase.size} phase(s)")
        a = (amplitude * np.cos(phase))[:, None]
        return cls(c0=offsets_for(a), a=a, b=(-amplitude * np.sin(phase))[:, None], omega=omega,
                   name=name)

    @classmethod
    def load(cls, path) -> "FourierGait":
        """Read a gait JSON file; a missing file or a file that is not a gait raises ValueError."""
        path = Path(path)
        try:
            data = read_user_json(path)
        except FileNotFoundError:
            raise ValueError(f"gait file not found: {path}") from None
        except OSError as err:
            raise ValueError(f"cannot read gait file {path}: {err}") from None
        try:
            return cls.from_dict(data)
        except ValueError as err:
            raise ValueError(f"gait file {path}: {err}") from None


#: the keys of a gait object
GAIT_KEYS = ("type", "name", "omega", "c0", "a", "b")


def _rows(value, key: str) -> np.ndarray:
    """Coefficients ``a`` or ``b`` as rows of equal length (one per joint); a flat list of
    numbers is one harmonic per joint."""
    if not isinstance(value, list) or not value:
        raise ValueError(f"gait coefficients {key} must be a list with one list of numbers per "
                         f"joint, got {value!r}")
    rows = [row if isinstance(row, list) else [row] for row in value]
    if len({len(row) for row in rows}) != 1 or any(not _numbers(row) for row in rows):
        raise ValueError(f"gait coefficients {key} must hold one list of N numbers per joint, "
                         f"every list as long, got {value!r}")
    return np.array(rows, dtype=float)


def _numbers(row) -> bool:
    return bool(row) and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                             for v in row)


def offsets_for(a, alpha0=None) -> np.ndarray:
    """The offsets c0 (rad) that make a gait with cosine coefficients ``a`` (n_joints, N) start
    at alpha(0) = ``alpha0`` (``None``: the protocol's start of a swimmer with n_joints joints,
    :func:`swimbench.protocol.alpha0_for`): c_i0 = alpha0_i - sum_k a_ik."""
    a = np.atleast_2d(np.asarray(a, dtype=float))
    alpha0 = np.asarray(alpha0_for(len(a) + 1) if alpha0 is None else alpha0, dtype=float)
    if len(a) != len(alpha0):
        raise ValueError(f"the gait has {len(a)} joints; the swimmer has {len(alpha0)}")
    return alpha0 - a.sum(axis=1)


def check_playable(gait: FourierGait, source: str, *, dt: float = DT, steps: int = EPISODE_STEPS,
                   alpha0=None, alpha_max: float = ALPHA_MAX, v_max: float = V_MAX,
                   tol: float = 1e-6) -> FourierGait:
    """``gait`` if the environment plays it exactly as written over ``steps`` steps, else a
    ValueError naming ``source``: one angle per joint of alpha0, alpha(0) = alpha0 (rad; ``None``:
    the protocol's start of a swimmer with the gait's joints), |alpha(t_k)| <= alpha_max (rad) and
    secant speeds |a_k| <= v_max (rad/s), each to ``tol``."""
    alpha0 = np.asarray(alpha0_for(gait.n_joints + 1) if alpha0 is None else alpha0, dtype=float)
    if gait.n_joints != len(alpha0):
        raise ValueError(f"{source}: the gait has {gait.n_joints} joints; the swimmer has "
                         f"{len(alpha0)}")
    start = gait(0.0)
    if np.max(np.abs(start - alpha0)) > tol:
        raise ValueError(f"{source}: the gait starts at alpha(0) = ({_angles(start)}) rad, but "
                         f"every episode of the {len(alpha0) + 1}-link swimmer starts at alpha0 = "
                         f"({_angles(alpha0)}); choose c0 so that alpha(0) = alpha0, or leave c0 "
                         f"out to have it chosen so")
    t = np.arange(steps + 1) * dt
    alpha = gait(t)
    k, j = np.unravel_index(np.argmax(np.abs(alpha)), alpha.shape)
    if abs(alpha[k, j]) > alpha_max + tol:
        raise ValueError(f"{source}: alpha_{j + 1} reaches {alpha[k, j]:.4g} rad at t = {t[k]:g} s, "
                         f"beyond the joint limit {alpha_max:g} rad")
    speed = np.abs(np.diff(alpha, axis=0)) / dt
    k, j = np.unravel_index(np.argmax(speed), speed.shape)
    if speed[k, j] > v_max + tol:
        raise ValueError(f"{source}: alpha_{j + 1} moves at {speed[k, j]:.4g} rad/s at "
                         f"t = {t[k]:g} s, beyond the speed limit {v_max:g} rad/s")
    return gait


def _angles(values) -> str:
    return ", ".join(f"{v:.4g}" for v in values)


def load_gait(path, **limits) -> FourierGait:
    """A gait file that the environment plays as written (:func:`check_playable`, with
    ``limits``: ``alpha_max``, ``v_max``, a protocol variant's); raises ValueError with one line
    naming the file otherwise."""
    return check_playable(FourierGait.load(path), str(path), **limits)


#: the paper's baseline gait's name, in gait files, run folder names and as a BGPS baseline (and
#: the id of the method that replays it, :mod:`swimbench.methods`)
BFG_NAME = "bfg"


def serpenoid(links: int = LINKS, amplitude: float = BFG_AMPLITUDE, lag: float = BFG_LAG,
              omega: float = BFG_OMEGA, name: str | None = None) -> FourierGait:
    """The travelling wave of a ``links``-link swimmer: alpha_j(t) = amplitude cos(omega t +
    (j - 1) lag) for its joints j = 1 .. links - 1, each leading the one before it by ``lag``
    (rad), so the wave runs from link N toward link 1, backward along the swimming direction +x.
    Amplitude in rad, omega in rad/s; c0 = 0, and with the defaults alpha(0) is the protocol's
    start (:func:`swimbench.protocol.alpha0_for`). For three links it is BFG."""
    if not is_int(links) or links < 2:
        raise ValueError(f"a serpenoid needs at least 2 links, got {links!r}")
    phases = [lag * j for j in range(int(links) - 1)]
    # 0.0 - x, not -x: the first joint's sine coefficient is +0.0, as BFG writes it
    return FourierGait(c0=[0.0] * len(phases), a=[[amplitude * math.cos(p)] for p in phases],
                       b=[[0.0 - amplitude * math.sin(p)] for p in phases], omega=omega,
                       name=name or f"serpenoid-{links}")


def bfg(links: int = LINKS) -> FourierGait:
    """The paper's baseline from geometry, alpha_1 = 0.6 cos t, alpha_2 = 0.6 cos(t + 1); for
    ``links`` links its serpenoid extension, the same amplitude, frequency and lag between
    neighbouring joints (:func:`serpenoid`: alpha_j = 0.6 cos(t + (j - 1)))."""
    return serpenoid(links, name=BFG_NAME)


class GaitPolicy:
    """Plays a gait in the environment: the action at step k is the secant velocity
    (alpha(t_{k+1}) - alpha(t_k)) / dt, with t_k = k dt read from the observation's time.

    ``predict`` follows Stable-Baselines3's signature, so a gait can be evaluated like a policy.
    Observations are (alpha_1, .., alpha_{n-1}, theta, t), single or batched; only t, the last
    entry, is read.

    :param gait: the gait to play.
    :param dt: the environment step, s.
    """

    def __init__(self, gait: FourierGait, dt: float = 0.04):
        self.gait = gait
        self.dt = float(dt)

    def actions(self, steps: int) -> np.ndarray:
        """The whole open-loop action sequence of ``steps`` steps, shape (steps, n_joints)."""
        alpha = self.gait(np.arange(steps + 1) * self.dt)
        return np.diff(alpha, axis=0) / self.dt

    def __call__(self, obs) -> np.ndarray:
        obs = np.asarray(obs, dtype=float)
        k = np.rint(obs[..., -1] / self.dt)
        return (self.gait((k + 1) * self.dt) - self.gait(k * self.dt)) / self.dt

    def predict(self, obs, state=None, episode_start=None, deterministic: bool = True):
        return self(obs), state
