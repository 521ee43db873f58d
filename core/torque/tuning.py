"""The torque IK solver's iteration limits, tolerances and step bounds (core.torque.kernels)."""

from __future__ import annotations

# |kappa| within this fraction of 1/R_min counts as on the bound
BOUND_REL = 1e-12

# reaching the target from a seed: Levenberg-Marquardt iterations, first damping, step bound
REACH_ITER = 200
REACH_LAMBDA0 = 1e-2
REACH_MAX_STEP = 1.0  # rad (scaled variables)
# projecting a trial point back onto the manifold: a few nearly undamped Gauss-Newton steps
PROJECT_ITER = 20
PROJECT_LAMBDA0 = 1e-8
# within this (cm) of the target, the projection's last Gauss-Newton step (residual ~ r^2 / cm)
# is taken unchecked: the trial's torque evaluation checks it
PROJECT_LAST_STEP = 3e-5
# damping of the Levenberg-Marquardt steps: decrease and increase factors, floor, the value a
# rejected step restarts from, and the ceiling past which the step gives up
LM_DECREASE = 0.1
LM_INCREASE = 10.0
LM_MIN = 1e-12
LM_RESTART = 1e-6
LM_MAX = 1e4

# Newton descent on the manifold
DESCENT_MAX_STEP = 1.0  # rad (scaled variables)
FD_STEP = 1e-7  # forward-difference step of the Lagrangian Hessian, scaled variables
RANK_REL = 1e-10  # singular values below this fraction of the largest span no direction
QR_RCOND = 1e-6  # below this ratio of R's diagonal entries an SVD decides the rank instead
RELEASE_REL = 1e-9  # a bound's wrong-sign multiplier must exceed this, relative to |grad|
RELEASES_PER_ITER = 4  # bound releases allowed per descent iteration (no cycling)
EIG_FLOOR_REL = 1e-8  # eigenvalues of the reduced Hessian are at least this x the largest
EIG_FLOOR_ABS = 1e-12
DECREMENT_REL = 1e-12  # Newton decrement below this x (1 + h): converged
POLISH_REL = 1e-6  # a whole convex Newton step from a decrement below this x (1 + h) is the last
ARMIJO = 1e-4  # sufficient-decrease constant of the line search
HALVINGS = 30  # line-search step halvings before giving up
JACOBI_SWEEPS = 50  # sweeps of the small symmetric eigensolver (it needs about 5)
JACOBI_OFF_REL = 1e-32  # converged when the off-diagonal square sum is below this x diagonal's
