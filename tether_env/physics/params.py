"""Physical parameters and model options, as frozen dataclasses validated at construction.

Names follow the symbols of Biswell & Puig-Suari (1999), Tables 1 and 2; every value is in SI units
(m, kg, s, rad). Kilometres appear only at the edges (configs, command lines, plots).

``r_cp`` and ``I_p`` are not given by the paper. The defaults are the values that
:func:`tether_env.analysis.calibration.calibrate_probe` finds when it fits the fast plate mode at
``l_t = 300 km, lambda = 0.5`` to the paper's ``6.86e-4 +/- 2.22j``; rerun it to check them.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, fields, replace
from typing import Literal

import numpy as np

from tether_env.physics.thrust import ThrustLaw

TetherDragModel = Literal["paper", "exact"]
_TETHER_DRAG_MODELS = ("paper", "exact")
#: The diurnal bulge amplitude eps allowed everywhere (the model, the packed vector's setter, the
#: environment's keyword, reset option and randomisation range), closed: beyond 0.9 the bulge's thin side
#: keeps less than a tenth of the mean density, and no start there can be trimmed.
BULGE_AMPLITUDE_RANGE = (0.0, 0.9)
#: The station-keeping thrust's time constants (s) and along-track thrust limits (N) accepted.
STATION_KEEPING_TIME_RANGE_S = (1.0, 1e5)
STATION_KEEPING_MAX_THRUST_RANGE_N = (0.0, 1e4)
#: numpy dtype kinds of real numbers: signed and unsigned integers, floating (not bool, complex, str, object).
REAL_DTYPE_KINDS = "iuf"


def is_real_number(value: object) -> bool:
    """Whether ``value`` is a real number: an int, a float, a numpy integer or floating scalar, or a 0-d
    array of one; not a bool, a string or bytes (which ``float()`` would convert), a complex or an object."""
    if isinstance(value, (bool, np.bool_)):
        return False
    if isinstance(value, numbers.Real):
        return True
    return isinstance(value, np.ndarray) and value.ndim == 0 and value.dtype.kind in REAL_DTYPE_KINDS


def check_range(
    name: str,
    value: float,
    low: float = -math.inf,
    high: float = math.inf,
    *,
    low_open: bool = False,
    high_open: bool = False,
) -> None:
    """Raise ``ValueError`` naming ``name``, its value and the allowed range unless ``value`` lies in it.

    Parameters
    ----------
    name
        The parameter's name, as the user spells it.
    value
        The value to check: a real number (:func:`is_real_number`; a string, a bool or anything else is rejected, not
        converted); NaN and infinities are always rejected.
    low, high
        The bounds of the allowed range.
    low_open, high_open
        Whether the bound itself is excluded.
    """
    lo = "(" if low_open or math.isinf(low) else "["
    hi = ")" if high_open or math.isinf(high) else "]"
    allowed = f"{lo}{low:g}, {high:g}{hi}"
    if not is_real_number(value):
        raise ValueError(f"{name} = {value!r} is not a number ({type(value).__name__}); allowed range {allowed}")
    v = float(value)
    value = v  # report numpy scalars as plain numbers
    ok = math.isfinite(v)
    ok = ok and (v > low if low_open else v >= low)
    ok = ok and (v < high if high_open else v <= high)
    if not ok:
        raise ValueError(f"{name} = {value!r} is outside the allowed range {allowed}")


def check_integer(name: str, value: object, low: int, high: int) -> None:
    """Raise ``ValueError`` naming ``name``, its value and the allowed range unless ``value`` is an integer
    (Python's or numpy's; a bool, a float or a string is rejected, not converted) in ``[low, high]``."""
    integral = isinstance(value, numbers.Integral) and not isinstance(value, (bool, np.bool_))
    if not integral or not low <= value <= high:
        raise ValueError(f"{name} = {value!r} must be an integer in [{low}, {high}]")


def _check_positive(obj: object, *names: str) -> None:
    for name in names:
        check_range(name, getattr(obj, name), 0.0, low_open=True)


@dataclass(frozen=True)
class MarsParams:
    """Mars and its atmosphere (paper Table 1).

    | field     | meaning                                   | unit    | paper value      |
    |-----------|-------------------------------------------|---------|------------------|
    | R_planet  | planet radius                             | m       | 3398 km          |
    | mu        | gravitational parameter                   | m^3/s^2 | 4.28e4 km^3/s^2  |
    | Omega_P   | rotation rate (atmosphere co-rotates)     | rad/s   | 7.069e-5         |
    | rho0      | reference density                         | kg/m^3  | 5.5e-8           |
    | r_ref     | reference radius (from planet centre)     | m       | 3507 km          |
    | H         | exponential scale height                  | m       | 8 km             |
    """

    R_planet: float = 3398e3
    mu: float = 4.28e13
    Omega_P: float = 7.069e-5
    rho0: float = 5.5e-8
    r_ref: float = 3507e3
    H: float = 8e3

    def __post_init__(self) -> None:
        _check_positive(self, "R_planet", "mu", "H", "r_ref")
        check_range("Omega_P", self.Omega_P, -1e-2, 1e-2)
        check_range("rho0", self.rho0, 0.0)


@dataclass(frozen=True)
class TetherSystemParams:
    """The orbiter, tether and probe (paper Table 2, plus the calibrated ``r_cp`` and ``I_p``).

    | field  | meaning                                                | unit     | paper value   |
    |--------|--------------------------------------------------------|----------|---------------|
    | m_o    | orbiter mass                                           | kg       | 1000          |
    | h_o    | orbiter altitude at equilibrium (above R_planet)       | m        | 300 km        |
    | eta    | tether linear density                                  | kg/m     | 0.3 kg/km     |
    | l_t    | tether length                                          | m        | 180-300 km    |
    | d      | tether diameter                                        | m        | 0.5 mm        |
    | C_Dt   | tether drag coefficient                                | -        | 2             |
    | m_p    | probe mass                                             | kg       | 500           |
    | A_p    | plate area                                             | m^2      | 50            |
    | C_Dp   | plate (Newtonian) normal-force coefficient             | -        | 4             |
    | A_s    | sphere cross-section                                   | m^2      | 1             |
    | C_Ds   | sphere drag coefficient                                | -        | 1             |
    | r_cp   | probe c.m. to plate centre of pressure                 | m        | not given     |
    | I_p    | probe pitch moment of inertia about its c.m.           | kg m^2   | not given     |
    """

    m_o: float = 1000.0
    h_o: float = 300e3
    eta: float = 0.3e-3
    l_t: float = 300e3
    d: float = 0.5e-3
    C_Dt: float = 2.0
    m_p: float = 500.0
    A_p: float = 50.0
    C_Dp: float = 4.0
    A_s: float = 1.0
    C_Ds: float = 1.0
    r_cp: float = 4.4513
    I_p: float = 385.47

    def __post_init__(self) -> None:
        _check_positive(self, "m_o", "h_o", "eta", "l_t", "d", "m_p", "r_cp", "I_p")
        for name in ("C_Dt", "A_p", "C_Dp", "A_s", "C_Ds"):
            check_range(name, getattr(self, name), 0.0)


@dataclass(frozen=True)
class ModelOptions:
    """Choices of the model that are not physical constants.

    | field                     | meaning                                                        | allowed        |
    |---------------------------|----------------------------------------------------------------|----------------|
    | atmosphere                | aerodynamic forces on (False: vacuum, for invariant checks)    | bool           |
    | tether_drag               | "paper": Eq. 2-4 approximation; "exact": normal-drag quadrature | paper, exact   |
    | bulge_amplitude           | diurnal bulge eps in rho * (1 + eps cos(phi - phi_b))          | [0, 0.9]       |
    | bulge_apex_longitude_rad  | phi_b, inertial longitude of the bulge apex                    | finite         |
    | density_scale             | multiplies rho0 (model mismatch studies)                       | (0, 100]       |
    | thrust_law                | "held": the input thrust as it is (the paper's case);          | held,          |
    |                           | "bulge_tracking": its along-track part times the bulge factor  | bulge_tracking,|
    |                           | 1 + eps cos(phi - phi_b) at the probe's longitude;             | station_keeping|
    |                           | "station_keeping": that, with its level following the tether's |                |
    |                           | pull on the orbiter (:mod:`tether_env.physics.thrust`); stored |                |
    |                           | as                                                             |                |
    |                           | a :class:`~tether_env.physics.thrust.ThrustLaw` (a str)        |                |
    | station_keeping_time_s    | the station-keeping law's time constant, s                     | [1, 1e5]       |
    | station_keeping_max_      | the station-keeping law's largest along-track thrust, N (the   | (0, 1e4]       |
    | thrust_N                  | propulsion's limit; about twice the 300 km equilibrium's 381 N) |                |

    Why ``bulge_tracking``: at the equilibrium the along-track thrust balances the drag, which the bulge
    changes by +/- eps over each orbit. With the thrust held, lambda alone must absorb that imbalance, and
    over whole orbits it does not always manage (see ``docs/orbit.md``); the orbiter that follows the
    bulge's known density cycle keeps the paper's force balance at every longitude. Without a bulge the two
    laws are the same.
    """

    atmosphere: bool = True
    tether_drag: TetherDragModel = "paper"
    bulge_amplitude: float = 0.0
    bulge_apex_longitude_rad: float = 0.0
    density_scale: float = 1.0
    thrust_law: ThrustLaw = ThrustLaw.HELD
    station_keeping_time_s: float = 300.0
    station_keeping_max_thrust_N: float = 800.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "thrust_law", ThrustLaw.parse(self.thrust_law))
        if not isinstance(self.atmosphere, bool):
            raise ValueError(f"atmosphere = {self.atmosphere!r} must be True or False")
        if self.tether_drag not in _TETHER_DRAG_MODELS:
            raise ValueError(f"tether_drag = {self.tether_drag!r} is not one of {_TETHER_DRAG_MODELS}")
        check_range("bulge_amplitude", self.bulge_amplitude, *BULGE_AMPLITUDE_RANGE)
        check_range("bulge_apex_longitude_rad", self.bulge_apex_longitude_rad)
        check_range("density_scale", self.density_scale, 0.0, 100.0, low_open=True)
        check_range("station_keeping_time_s", self.station_keeping_time_s, *STATION_KEEPING_TIME_RANGE_S)
        check_range(
            "station_keeping_max_thrust_N",
            self.station_keeping_max_thrust_N,
            *STATION_KEEPING_MAX_THRUST_RANGE_N,
            low_open=True,
        )


@dataclass(frozen=True)
class TetherModel:
    """Everything the equations of motion need: planet, system and options."""

    mars: MarsParams = MarsParams()
    system: TetherSystemParams = TetherSystemParams()
    options: ModelOptions = ModelOptions()

    def __post_init__(self) -> None:
        for name, cls in (("mars", MarsParams), ("system", TetherSystemParams), ("options", ModelOptions)):
            if not isinstance(getattr(self, name), cls):
                raise ValueError(f"{name} must be a {cls.__name__}, got {type(getattr(self, name)).__name__}")

    def replace(self, **changes: object) -> TetherModel:
        """A copy with fields of ``mars``, ``system`` or ``options`` changed by name.

        ``model.replace(l_t=210e3, bulge_amplitude=0.25)`` is the usual way to make a variant.
        """
        groups = {"mars": {}, "system": {}, "options": {}}
        owners = {f.name: g for g in groups for f in fields(getattr(self, g))}
        for key, value in changes.items():
            if key not in owners:
                raise ValueError(f"unknown model parameter {key!r}; known: {sorted(owners)}")
            groups[owners[key]][key] = value
        return TetherModel(
            mars=replace(self.mars, **groups["mars"]),
            system=replace(self.system, **groups["system"]),
            options=replace(self.options, **groups["options"]),
        )

    @property
    def total_mass(self) -> float:
        """Orbiter, tether and probe together, kg."""
        s = self.system
        return s.m_o + s.eta * s.l_t + s.m_p


#: The tether's breaking tension, N: Kevlar 49's 3.6 GPa on Table 2's 0.5 mm diameter (707 N; see
#: :class:`FlexibleTetherParams` for why Kevlar).
TETHER_STRENGTH_N = 3.6e9 * math.pi * 0.25e-3**2
#: The flexible tether's axial stiffness EA accepted, N: from a soft braid's 1 kN to the 1e11 N that makes it
#: the rigid rod's stiff limit (the plate mode returns to the rod's value only for EA of order 1e9-1e10 N).
AXIAL_STIFFNESS_RANGE_N = (1e3, 1e11)
#: Segments of the bead mesh accepted.
SEGMENTS_RANGE = (1, 200)
#: The strain-rate damping's retardation time accepted, s.
DAMPING_TIME_RANGE_S = (0.0, 10.0)


@dataclass(frozen=True)
class FlexibleTetherParams:
    """The lumped-mass (bead) tether's own parameters (:mod:`tether_env.physics.bead`); its length, density,
    diameter and drag coefficient are the rigid model's (:class:`TetherSystemParams`).

    | field            | meaning                                                    | unit | default | allowed     |
    |------------------|------------------------------------------------------------|------|---------|-------------|
    | EA               | axial stiffness (Young's modulus times the cross-section)  | N    | 24 kN   | [1e3, 1e11] |
    | n_segments       | segments from the attachment point to the orbiter          | -    | 20      | [1, 200]    |
    | damping_time_s   | strain-rate damping: tension EA (strain + tau strain rate) | s    | 0.1     | [0, 10]     |
    | bottom_segment_m | the longest the segment at the probe may be; the mesh      | m    | 1000    | > 0         |
    |                  | grows geometrically from it to the orbiter                 |      |         |             |

    Why EA = 24 kN: Table 2's eta = 0.3 kg/km and d = 0.5 mm give a density of 1,528 kg/m^3, which fits an
    aramid fibre (Kevlar 49: 1,440 kg/m^3, E = 124-131 GPa, strength 3.6 GPa) and not Spectra; E = 120 GPa on
    the 0.196 mm^2 section is 23.6 kN. A braid of the same fibre is softer (12-20 kN), PBO stiffer (about
    53 kN). Why a graded mesh: the segment at the probe carries most of the tether's drag (the density falls
    by e every 8 km of height), and a uniform 30 km segment there puts the probe kilometres too low.
    """

    EA: float = 24e3
    n_segments: int = 20
    damping_time_s: float = 0.1
    bottom_segment_m: float = 1000.0

    def __post_init__(self) -> None:
        check_range("EA", self.EA, *AXIAL_STIFFNESS_RANGE_N)
        check_integer("n_segments", self.n_segments, *SEGMENTS_RANGE)
        check_range("damping_time_s", self.damping_time_s, *DAMPING_TIME_RANGE_S)
        check_range("bottom_segment_m", self.bottom_segment_m, 0.0, low_open=True)

    def segment_lengths(self, l_t: float) -> np.ndarray:
        """The unstretched lengths of the segments (m, shape ``(n_segments,)``, from the probe up), summing to
        ``l_t``: uniform when ``l_t / n_segments`` is at most ``bottom_segment_m``, otherwise growing by a
        constant ratio from ``bottom_segment_m`` at the probe."""
        check_range("l_t", l_t, 0.0, low_open=True)
        n = int(self.n_segments)
        if n == 1 or l_t / n <= self.bottom_segment_m:
            return np.full(n, l_t / n)
        first = self.bottom_segment_m
        # The ratio q > 1 with first * (q^n - 1) / (q - 1) = l_t, by bisection (the sum grows with q).
        low, high = 1.0, 2.0
        while first * (high**n - 1.0) / (high - 1.0) < l_t:
            high *= 2.0
        for _ in range(200):
            q = 0.5 * (low + high)
            if first * (q**n - 1.0) / (q - 1.0) < l_t:
                low = q
            else:
                high = q
        lengths = first * q ** np.arange(n)
        return lengths * (l_t / lengths.sum())
