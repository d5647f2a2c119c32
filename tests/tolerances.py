"""The one central place for test tolerances against analytic reference cases."""

# Analytic identities evaluated in floating point (round trips, closed forms).
EXACT = 1e-12
# Closed forms evaluated through iterative solvers or quadrature.
SOLVER = 1e-9
# Finite-difference comparisons (central differences, relative).
FD_REL = 1e-6
# Inverse-kinematics tip residual (m).
IK_POS_M = 1e-6
# Reference simulator (extensible Cosserat rod, RK4) against an inextensible closed form.
SIM_REL = 1e-6
