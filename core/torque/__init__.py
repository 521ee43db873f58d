"""Joint torques: the statics of the chain under payload and joint weights (statics) and the
torque-minimising IK (solve, over the compiled solver in kernels; reference is its plain
scipy counterpart that the tests and the benchmark compare it with)."""

from .solve import TorqueIKResult, default_seeds, min_torque_ik
from .statics import DEFAULT_GRAVITY, tip_and_torques, torque_objective

__all__ = [
    "DEFAULT_GRAVITY",
    "TorqueIKResult",
    "default_seeds",
    "min_torque_ik",
    "tip_and_torques",
    "torque_objective",
]
