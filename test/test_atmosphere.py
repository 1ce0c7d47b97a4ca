"""ISA (core/atmosphere.py): the standard's values at its layer bases, continuity, range."""

import math

import pytest

from dmpc_pitch.core import atmosphere


@pytest.mark.parametrize("h_m, T_K, p_Pa, rho", [(0.0, 288.15, 101325.0, 1.2250),
                                                  (11000.0, 216.65, 22632.06, 0.36392),
                                                  (20000.0, 216.65, 5474.889, 0.088035)])
def test_isa_matches_the_standard_at_its_layer_bases(h_m, T_K, p_Pa, rho):
    """U.S. Standard Atmosphere 1976 / ISO 2533, Table 4 (geopotential layer bases)."""
    assert atmosphere.temperature_K(h_m) == pytest.approx(T_K, abs=1e-9)
    assert atmosphere.pressure_Pa(h_m) == pytest.approx(p_Pa, rel=1e-5)
    assert atmosphere.density_kg_m3(h_m) == pytest.approx(rho, rel=1e-4)


def test_isa_is_continuous_at_the_tropopause_and_refuses_outside():
    h = atmosphere.H_TROPOPAUSE_M
    assert atmosphere.density_kg_m3(h - 1e-6) == pytest.approx(atmosphere.density_kg_m3(h + 1e-6), rel=1e-9)
    for bad in (-501.0, 20001.0, math.nan):
        with pytest.raises(ValueError, match="altitude"):
            atmosphere.density_kg_m3(bad)
