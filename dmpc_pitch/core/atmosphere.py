"""The ISA standard atmosphere, troposphere and lower stratosphere (0 to 20 km).

Source: ISO 2533:1975 *Standard Atmosphere*, identical below 32 km to the U.S. Standard
Atmosphere 1976 (NOAA-S/T 76-1562), eq. (23), (33a), (33b) and Table 4 (layer bases):
geopotential altitude h [m], sea-level base T0 = 288.15 K, p0 = 101 325 Pa, the
troposphere's lapse rate L = 0.0065 K/m up to 11 km, then an isothermal layer at
216.65 K up to 20 km; g0 = 9.80665 m/s^2, R = 287.05287 J/(kg K) (dry air).

    troposphere (h <= 11 km):   T = T0 - L h,     p = p0 (T / T0)^(g0 / (R L))
    lower stratosphere:         T = T11,          p = p11 exp(-g0 (h - 11 km) / (R T11))
    density (ideal gas):        rho = p / (R T)

p11 is the troposphere's pressure at 11 km (22 632 Pa), so p and rho are continuous.
At sea level rho = 1.2250 kg/m^3, the value of ``RocketParams.rho_kg_m3``
(docs/paper_gaps.md, gap 1). Compressibility is not modelled anywhere in the package;
the dynamic pressure is q = rho V^2 / 2 (eq. (2)).
"""

from __future__ import annotations

import math

T0_K = 288.15                  # sea-level temperature
P0_PA = 101_325.0              # sea-level pressure
LAPSE_K_M = 0.0065             # troposphere lapse rate
G0_M_S2 = 9.80665              # standard gravity
R_J_KG_K = 287.05287           # specific gas constant of dry air
H_TROPOPAUSE_M = 11_000.0
H_MAX_M = 20_000.0             # top of the isothermal layer (validity of this module)
H_MIN_M = -500.0               # ISO 2533 tabulates from -2 km; the package allows -500 m
T11_K = T0_K - LAPSE_K_M * H_TROPOPAUSE_M
_EXPONENT = G0_M_S2 / (R_J_KG_K * LAPSE_K_M)
P11_PA = P0_PA * (T11_K / T0_K) ** _EXPONENT


def temperature_K(h_m: float) -> float:
    """ISA temperature [K] at geopotential altitude ``h_m`` [m]."""
    return T0_K - LAPSE_K_M * h_m if h_m <= H_TROPOPAUSE_M else T11_K


def pressure_Pa(h_m: float) -> float:
    """ISA static pressure [Pa] at ``h_m`` [m]."""
    if h_m <= H_TROPOPAUSE_M:
        return P0_PA * ((T0_K - LAPSE_K_M * h_m) / T0_K) ** _EXPONENT
    return P11_PA * math.exp(-G0_M_S2 * (h_m - H_TROPOPAUSE_M) / (R_J_KG_K * T11_K))


def density_kg_m3(h_m: float) -> float:
    """ISA air density [kg/m^3] at ``h_m`` [m] (ValueError outside [-500, 20000] m)."""
    if not (H_MIN_M <= h_m <= H_MAX_M):
        raise ValueError(f"altitude {h_m!r} m: expected a value in [{H_MIN_M:g}, {H_MAX_M:g}] m "
                         "(ISA troposphere and lower stratosphere)")
    return pressure_Pa(h_m) / (R_J_KG_K * temperature_K(h_m))


def dynamic_pressure_Pa(density: float, airspeed_m_s: float) -> float:
    """q = rho V^2 / 2 [Pa], eq. (2)."""
    return 0.5 * density * airspeed_m_s * airspeed_m_s
