"""The disturbances and errors of one closed-loop episode, as data, and the true vehicle they make.

`draw` turns the ranges of configs/closedloop.toml (and the initial-state box of configs/dispersion.toml)
into one episode's `Disturbance`, from numpy's default_rng([seed, index]): each quantity takes one uniform
number in a fixed order, whatever the ranges, so widening one range leaves every other draw as it was, and
episode i is the same in a run of 10 and a run of 1000. Ranges [0, 0] give exactly zero: the nominal
closed loop.

`TrueVehicle` is what the guidance flies: the problem's 6-DOF field (`ocp.model`, the one source of the
dynamics) with the delivered thrust, the true inertia and centre of pressure, and the air load computed
on the velocity relative to the wind. The guidance itself plans with the nominal model and its own mass
estimate.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from scipy.special import ndtri

from ocp.model import vector_field_np
from ocp.problem import IM, IQ, IR, IV

from compare.sweeps.dispersion import AXES

MAX_GUSTS = 10  # gust draws made per episode (the first gust_count are used): a fixed consumption


@dataclass(frozen=True)
class Gust:
    onset: float
    duration: float
    amplitude: tuple   # the peak gust velocity, inertial (3,)

    def at(self, t: float) -> np.ndarray:
        """The 1-cosine gust: continuous, zero outside [onset, onset + duration]."""
        phase = (t - self.onset) / self.duration
        if not 0.0 < phase < 1.0:
            return np.zeros(3)
        return 0.5 * (1.0 - math.cos(2.0 * math.pi * phase)) * np.asarray(self.amplitude)


@dataclass(frozen=True)
class Disturbance:
    offsets: dict                 # initial-state offsets, dispersion.AXES names
    wind_speed: float = 0.0       # at the reference altitude
    wind_direction_deg: float = 0.0
    shear_exponent: float = 0.0
    gusts: tuple = ()
    thrust_error: float = 0.0     # relative magnitude error
    misalignment_deg: float = 0.0
    misalignment_azimuth_deg: float = 0.0
    mass_error: float = 0.0       # true mass minus the guidance's estimate
    inertia_error_x: float = 0.0
    inertia_error_t: float = 0.0  # transverse, J_y = J_z
    cp_offset: float = 0.0        # along the body x-axis

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["gusts"] = [dataclasses.asdict(g) for g in self.gusts]
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "Disturbance":
        d = dict(d)
        d["gusts"] = tuple(Gust(g["onset"], g["duration"], tuple(g["amplitude"])) for g in d.get("gusts", ()))
        return cls(**d)

    @property
    def is_zero(self) -> bool:
        return self == nominal()


def norm3(v) -> float:
    """|v| of a 3-vector, summed in order: the same bits in every process. np.linalg.norm (BLAS ddot) gave
    gust axes that differed in the last bit between processes, so a stored episode's recomputed
    fingerprint did not match and the episode was left out as stale (2 of 20 RK4 episodes)."""
    a, b, c = (float(x) for x in v)
    return math.sqrt(a * a + b * b + c * c)


def nominal() -> Disturbance:
    return Disturbance(offsets={a: 0.0 for a, _, _ in AXES})


def draw(dcfg: dict, box: dict | None, seed: int, index: int) -> Disturbance:
    """Episode `index`'s disturbance. `dcfg`: the disturbance tables of closedloop_config; `box`: the
    dispersion ranges when the initial state is dispersed (None: nominal initial state)."""
    rng = np.random.default_rng([seed, index])

    def value(table: str, key: str) -> float:
        lo, hi = dcfg[table][key]
        u = rng.random()
        if dcfg[table]["distribution"] == "normal":  # a 3-sigma box around the centre
            return float(np.clip(0.5 * (lo + hi) + (hi - lo) / 6.0 * np.clip(ndtri(u), -3.0, 3.0), lo, hi))
        return float(lo + (hi - lo) * u)

    u0 = rng.random(len(AXES))
    offsets = {a: (float(box[a][0] + (box[a][1] - box[a][0]) * u0[j]) if box else 0.0)
               for j, (a, _, _) in enumerate(AXES)}
    speed, direction = value("wind", "speed"), 360.0 * rng.random()
    lo, hi = dcfg["wind"]["gust_count"]
    count = lo + min(int(rng.random() * (hi - lo + 1)), hi - lo)
    gusts = []
    for i in range(MAX_GUSTS):
        amp, dur, onset = value("wind", "gust_amplitude"), value("wind", "gust_duration"), value("wind", "gust_onset")
        axis = rng.standard_normal(3)
        axis /= max(norm3(axis), 1e-300)
        if i < count and amp > 0.0:
            gusts.append(Gust(onset, dur, tuple(float(v) for v in amp * axis)))
    thrust_error, mis, azimuth = value("thrust", "magnitude_error"), value("thrust", "misalignment_deg"), \
        360.0 * rng.random()
    mass_error, jx, jt, cp = (value("vehicle", "mass_error"), value("vehicle", "inertia_error"),
                              value("vehicle", "inertia_error"), value("vehicle", "cp_offset"))
    # an angle without a size is no disturbance: zero, so that all sizes zero is exactly `nominal()`
    direction, azimuth = (direction if speed else 0.0), (azimuth if mis else 0.0)
    return Disturbance(offsets=offsets, wind_speed=speed, wind_direction_deg=direction,
                       shear_exponent=float(dcfg["wind"]["shear_exponent"]) if speed else 0.0, gusts=tuple(gusts),
                       thrust_error=thrust_error, misalignment_deg=mis, misalignment_azimuth_deg=azimuth,
                       mass_error=mass_error, inertia_error_x=jx, inertia_error_t=jt, cp_offset=cp)


def _rotation(axis, angle: float) -> np.ndarray:
    """Rodrigues' rotation by `angle` about the unit `axis`."""
    a = np.asarray(axis, float)
    K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * K @ K


class TrueVehicle:
    """The vehicle as it flies under a Disturbance (module docstring)."""

    def __init__(self, problem, dist: Disturbance):
        self.problem, self.dist = problem, dist
        J = problem.J_B
        # the true inertia and centre of pressure: the same field, other numbers
        self.true_problem = dataclasses.replace(
            problem, J_B=(J[0] * (1.0 + dist.inertia_error_x), J[1] * (1.0 + dist.inertia_error_t),
                          J[2] * (1.0 + dist.inertia_error_t)),
            r_cpB=(problem.r_cpB[0] + dist.cp_offset, problem.r_cpB[1], problem.r_cpB[2]))
        az = math.radians(dist.misalignment_azimuth_deg)
        self.engine = (1.0 + dist.thrust_error) * _rotation((0.0, math.cos(az), math.sin(az)),
                                                            math.radians(dist.misalignment_deg))
        d = math.radians(dist.wind_direction_deg)
        self.wind_ref = dist.wind_speed * np.array([0.0, math.cos(d), math.sin(d)])  # horizontal: x is up
        self.h_ref = float(problem.x_init[IR.start])
        self.calm = dist.wind_speed == 0.0 and not dist.gusts

    def thrust(self, u) -> np.ndarray:
        """The delivered body-frame thrust for a commanded one."""
        return self.engine @ np.asarray(u, float)

    def wind(self, t: float, x) -> np.ndarray:
        """The inertial wind at time t and the vehicle's altitude."""
        w = np.zeros(3)
        if self.dist.wind_speed:
            h = max(float(x[IR.start]), 0.0) / self.h_ref
            w = w + self.wind_ref * (h ** self.dist.shear_exponent if self.dist.shear_exponent else 1.0)
        for g in self.dist.gusts:
            w = w + g.at(t)
        return w

    def field(self, t: float, x, u) -> np.ndarray:
        """dx/dt on the true vehicle under the commanded thrust u (held)."""
        x = np.asarray(x, float)
        if self.calm:
            return vector_field_np(x, self.thrust(u), self.true_problem)
        # ocp.model reads the velocity once for the kinematics and once for the air load: hand it the
        # air-relative velocity and put the ground velocity back into r' (the only other place it enters)
        rel = x.copy()
        rel[IV] -= self.wind(t, x)
        f = vector_field_np(rel, self.thrust(u), self.true_problem)
        f[IR] = x[IV]
        return f

    def initial_state(self, x_believed) -> np.ndarray:
        """The true initial state of an episode whose guidance starts from `x_believed`."""
        x = np.array(x_believed, float)
        x[IM] += self.dist.mass_error
        return x

    def estimate(self, x_true) -> np.ndarray:
        """The state the guidance measures: exact but for its mass estimate (the constant bias), with the
        attitude renormalized (a navigation filter's output is a unit quaternion; the integrator's is one
        to ~1e-10, and the planner's problem takes a unit quaternion only)."""
        x = np.array(x_true, float)
        x[IM] -= self.dist.mass_error
        x[IQ] /= np.linalg.norm(x[IQ])
        return x
