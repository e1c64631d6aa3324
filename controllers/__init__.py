"""Pure-numpy control laws of the heli2dof project.

ANNIBOCC (Zhao et al. 2023, eqs. 16, 26, 27) and the lab baselines (sliding mode, LQR+I,
PID), the reference generators, and the controller protocol. Never imports mujoco, rerun,
pymavlink or twin: this package runs unchanged on a lab PC.
"""

from controllers.annibocc import ANNIBOCC, DEFAULT_K_A, ANNIBOCCGains
from controllers.annibocc_batch import BatchANNIBOCC
from controllers.base import Controller, ControlOutput, Reference
from controllers.errors import ConstraintBreach, ControllerError, NonFiniteOutput
from controllers.lqr import LQRController, lqr_gains
from controllers.model import HeliModel
from controllers.pid import PIDController
from controllers.rbf import RBFNetwork, hypercube_centres
from controllers.references import (
    REFERENCE_NAMES,
    PaperSinusoid,
    Ramp,
    ReferenceGenerator,
    Sinusoid,
    SquareWave,
    Step,
    make_reference,
)
from controllers.registry import CONTROLLER_NAMES, make_controller
from controllers.smc import SlidingModeController

__all__ = [
    "ANNIBOCC", "ANNIBOCCGains", "BatchANNIBOCC", "DEFAULT_K_A", "SlidingModeController",
    "LQRController", "lqr_gains", "PIDController", "Controller", "ControlOutput", "Reference",
    "ControllerError", "ConstraintBreach", "NonFiniteOutput", "HeliModel", "RBFNetwork",
    "hypercube_centres", "ReferenceGenerator", "Sinusoid", "PaperSinusoid", "Step",
    "SquareWave", "Ramp", "REFERENCE_NAMES", "make_reference", "CONTROLLER_NAMES",
    "make_controller",
]
