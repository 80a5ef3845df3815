import math

from hypothesis import given
from hypothesis import strategies as st

from daemon.core.command import Command
from daemon.core.vehicle import Vehicle, body_from_wheels, geometry_usable, wheel_speeds_radps

finite = st.floats(min_value=-10.0, max_value=10.0, allow_nan=False)


def test_straight_line_wheels_equal() -> None:
    left, right = wheel_speeds_radps(Command(1.33, 0.0), Vehicle())
    assert math.isclose(left, 10.0) and math.isclose(right, 10.0)


def test_spin_on_the_spot_wheels_opposite() -> None:
    # omega = 1 rad/s on a 0.5 m track: rims at -/+0.25 m/s.
    left, right = wheel_speeds_radps(Command(0.0, 1.0), Vehicle())
    assert math.isclose(left, -0.25 / 0.133) and math.isclose(right, 0.25 / 0.133)


@given(finite, finite, st.floats(0.9, 1.1), st.floats(0.9, 1.1))
def test_round_trip(v: float, w: float, ml: float, mr: float) -> None:
    veh = Vehicle(left_radius_multiplier=ml, right_radius_multiplier=mr)
    back = body_from_wheels(*wheel_speeds_radps(Command(v, w), veh), veh)
    assert math.isclose(back.v_mps, v, abs_tol=1e-9)
    assert math.isclose(back.omega_radps, w, abs_tol=1e-9)


def test_geometry_usable_needs_finite_positive_track_and_radii() -> None:
    assert geometry_usable(Vehicle())
    for bad in (0.0, -0.5, math.nan, math.inf):
        assert not geometry_usable(Vehicle(track_m=bad))
        assert not geometry_usable(Vehicle(wheel_radius_m=bad))
    assert not geometry_usable(Vehicle(left_radius_multiplier=0.0))
    assert not geometry_usable(Vehicle(right_radius_multiplier=math.nan))
