"""The check values of the paper's path (constant 0.8 m/s, plan 45 deg, elevation 45 deg, 0.25 s from home),
as the study states them: one place for every test that compares a pipeline with them."""

#: theta_i(0.25 s) (deg), quoted to 4 decimals: compare to half a unit of the last digit.
THETA_END_DEG = (-37.3024, -19.1356, -12.3278)
THETA_END_DEG_ATOL = 5e-5
#: omega_i(0) (rad/s), quoted to 6 decimals.
OMEGA_0 = (-2.324111, -1.315798, -0.946730)
OMEGA_0_ATOL = 5e-7
