"""Water types for the underwater image-formation model (per camera channel R, G, B).

The renderer uses the revised underwater image-formation model of Akkaynak & Treibitz (2018,
"A revised underwater image formation model", CVPR), which gives the direct signal and the
backscatter separate coefficients::

    I_c = J_c · exp(−β_D,c · r) + B∞_c · (1 − exp(−β_B,c · r))

with the scene radiance ``J_c`` lit by downwelling light ``E_c(d) ∝ exp(−K_d,c · d)`` at water
depth ``d``. Where the numbers come from:

- ``k_d``: Jerlov's (1976, *Marine Optics*) downwelling diffuse attenuation spectra K_d(λ) of his
  oceanic (I, III) and coastal (1C…7C) water types, the reference spectra that Solonenko &
  Mobley (2015, "Inherent optical properties of Jerlov water types", Appl. Opt. 54:5392) fit;
  taken at ≈600 nm (R), 525 nm (G) and 475 nm (B) and rounded to two figures (approximate).
- ``beta_d``: set to K_d, following Akkaynak et al. (2017, "What is the space of attenuation
  coefficients in underwater computer vision?", CVPR), who derive camera-channel attenuation
  from the Jerlov types; the range/reflectance dependence of β_D that the revised model
  describes is ignored.
- ``beta_b``: of the order of the beam attenuation c = a + b of each type (the revised model
  ties the backscatter coefficient to c, not to K_d), using the absorption/scattering magnitudes
  of Solonenko & Mobley (2015). These are rounded rendering choices, not measurements.
- ``b_inf``: the veiling-light colour in linear image units after the camera's exposure and
  partial white balance, chosen to match the hue of photographs taken in each water type.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from uivnav.errors import UivnavError

RGB = tuple[float, float, float]


@dataclass(frozen=True)
class WaterType:
    """Per-channel (R, G, B) optical properties of the water; coefficients in 1/m."""

    name: str
    beta_d: RGB
    beta_b: RGB
    b_inf: RGB
    k_d: RGB

    def __post_init__(self) -> None:
        for field_name in ("beta_d", "beta_b", "b_inf", "k_d"):
            value = getattr(self, field_name)
            if len(value) != 3 or not all(math.isfinite(float(v)) for v in value):
                raise UivnavError(
                    f"water {self.name!r}: {field_name} must be 3 numbers, got {value!r}"
                )
            object.__setattr__(self, field_name, tuple(float(v) for v in value))
        for field_name in ("beta_d", "beta_b", "k_d"):
            value = getattr(self, field_name)
            if not all(0.0 <= v <= 10.0 for v in value):
                raise UivnavError(
                    f"water {self.name!r}: {field_name} must be in [0, 10] 1/m, got {value}"
                )
        if not all(0.0 <= v <= 1.0 for v in self.b_inf):
            raise UivnavError(f"water {self.name!r}: b_inf must be in [0, 1], got {self.b_inf}")

    def to_dict(self) -> dict:
        return asdict(self)

    def as_array(self) -> np.ndarray:
        """(4, 3) float32: rows beta_d, beta_b, b_inf, k_d."""
        return np.array([self.beta_d, self.beta_b, self.b_inf, self.k_d], np.float32)


def _jerlov(name: str, k_d: RGB, beta_b: RGB, b_inf: RGB) -> WaterType:
    """A preset with β_D = K_d (see the module docstring)."""
    return WaterType(name, beta_d=k_d, beta_b=beta_b, b_inf=b_inf, k_d=k_d)


# Ordered from clearest to most turbid; random_water interpolates between neighbours.
#              name           K_d = β_D (R, G, B)   β_B (R, G, B)        B∞ (R, G, B)
WATER_TYPES: dict[str, WaterType] = {
    w.name: w
    for w in (
        _jerlov("ocean_I", (0.24, 0.043, 0.018), (0.26, 0.05, 0.025), (0.006, 0.07, 0.17)),
        _jerlov("ocean_III", (0.30, 0.088, 0.10), (0.36, 0.18, 0.20), (0.012, 0.10, 0.15)),
        _jerlov("coastal_1C", (0.31, 0.11, 0.17), (0.42, 0.27, 0.32), (0.018, 0.12, 0.12)),
        _jerlov("coastal_3C", (0.35, 0.17, 0.29), (0.50, 0.38, 0.46), (0.03, 0.13, 0.09)),
        _jerlov("coastal_5C", (0.40, 0.25, 0.42), (0.62, 0.52, 0.62), (0.045, 0.13, 0.065)),
        _jerlov("coastal_7C", (0.48, 0.37, 0.64), (0.85, 0.75, 0.90), (0.06, 0.115, 0.05)),
    )
}
DEFAULT_WATER = "coastal_1C"


def water_type(name: str | WaterType) -> WaterType:
    """A preset by name (a WaterType passes through)."""
    if isinstance(name, WaterType):
        return name
    if name not in WATER_TYPES:
        raise UivnavError(f"unknown water type {name!r}; known: {', '.join(WATER_TYPES)}")
    return WATER_TYPES[name]


def random_water(rng: np.random.Generator, turbid_max: str = "coastal_7C") -> WaterType:
    """A random water between two neighbouring presets (log-interpolated coefficients, linear
    veiling light), then jittered ±10 %: variety for datasets. ``turbid_max`` caps the range."""
    names = list(WATER_TYPES)
    if turbid_max not in WATER_TYPES:
        raise UivnavError(f"unknown water type {turbid_max!r}; known: {', '.join(names)}")
    top = names.index(turbid_max)
    if top == 0:
        i, t = 0, 0.0
    else:
        i = int(rng.integers(0, top))
        t = float(rng.uniform())
    a = WATER_TYPES[names[i]].as_array().astype(np.float64)
    b = WATER_TYPES[names[min(i + 1, top)]].as_array().astype(np.float64)
    mix = np.exp((1 - t) * np.log(a + 1e-6) + t * np.log(b + 1e-6))
    mix[2] = (1 - t) * a[2] + t * b[2]
    mix *= rng.uniform(0.9, 1.1, size=mix.shape)
    mix[2] = np.clip(mix[2], 0.0, 1.0)
    return WaterType(
        f"mix_{names[i]}_{t:.2f}",
        tuple(mix[0]),
        tuple(mix[1]),
        tuple(mix[2]),
        tuple(mix[3]),
    )


def randomized_water(rng: np.random.Generator) -> WaterType:
    """Domain-randomized water: from a clear pool to turbid, with independent per-channel
    attenuation (any colour cast, not only the Jerlov blue-green), backscatter of its own
    strength and a random veiling-light colour. Drawn from ``rng`` alone."""
    clarity = rng.uniform(0.0, 1.0)  # 0: clear pool, 1: turbid
    base = math.exp(math.log(0.02) + clarity * (math.log(0.6) - math.log(0.02)))
    beta_d = np.clip(base * np.exp(rng.normal(0.0, 0.6, 3)), 0.005, 2.0)
    beta_b = np.clip(beta_d * rng.uniform(0.6, 2.5, 3), 0.005, 3.0)
    k_d = np.clip(beta_d * rng.uniform(0.4, 1.2, 3), 0.0, 2.0)
    tint = rng.uniform(0.3, 1.0, 3)
    b_inf = np.clip(tint / tint.max() * rng.uniform(0.02, 0.35), 0.0, 1.0)
    return WaterType(f"dr_{clarity:.2f}", tuple(beta_d), tuple(beta_b), tuple(b_inf), tuple(k_d))
