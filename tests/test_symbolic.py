"""SymPy's KanesMethod against the hand-derived (4.54)-(4.55) (optional extra)."""

import pytest

sympy = pytest.importorskip("sympy", reason="symbolic extra not installed")

from cubex_pin.symbolic import compare_with_hand_derived  # noqa: E402


def test_corrected_equations_equal_sympy_exactly():
    result = compare_with_hand_derived("corrected")
    assert result.agrees


def test_printed_equations_miss_I_w0_cross_term():
    result = compare_with_hand_derived("printed")
    assert not result.agrees
    assert result.mass_matrix_difference == sympy.zeros(6, 6)
    from cubex_pin.symbolic import derive

    _, _, s = derive()
    u = s["u"]
    expected = s["I_w0"] * (u[1] * u[5] - u[2] * u[4])  # first row of I_w0 ω_c × ω_w
    assert sympy.simplify(result.forcing_difference[0] - expected) == 0
    assert all(result.forcing_difference[i] == 0 for i in range(3, 6))
