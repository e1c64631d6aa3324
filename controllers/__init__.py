"""Pure-numpy control laws of the heli2dof project.

ANNIBOCC (Zhao et al. 2023, eqs. 16, 26, 27) and the lab baselines (sliding mode, LQR+I,
PID), the reference generators, and the controller protocol. Never imports mujoco, rerun,
pymavlink or twin: this package runs unchanged on a lab PC.
"""

from controllers.annibocc import ANNIBOCC, DEFAULT_K_A, ANNIBOCCGains
from controllers.annibocc_batch import BatchANNIBOCC
from controllers.base import Controller, ControlOutput, Reference
from controllers.errors import ConstraintBreach, ControllerError, NonFiniteOutput
from controllers.gains import GainError, Gains
from controllers.lqr import LQRController, LQRGains, lqr_gains
from controllers.model import HeliModel
from controllers.pid import PIDController, PIDGains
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
from controllers.registry import (
    CONTROLLER_NAMES,
    REGISTRY,
    ControllerEntry,
    controller_entry,
    make_controller,
)
from controllers.smc import SlidingModeController, SMCGains

__all__ = [
    "ANNIBOCC", "ANNIBOCCGains", "BatchANNIBOCC", "DEFAULT_K_A", "SlidingModeController",
    "LQRController", "lqr_gains", "PIDController", "Controller", "ControlOutput", "Reference",
    "ControllerError", "ConstraintBreach", "NonFiniteOutput", "HeliModel", "RBFNetwork",
    "hypercube_centres", "ReferenceGenerator", "Sinusoid", "PaperSinusoid", "Step",
    "SquareWave", "Ramp", "REFERENCE_NAMES", "make_reference", "CONTROLLER_NAMES",
    "make_controller", "REGISTRY", "ControllerEntry", "controller_entry", "Gains", "GainError",
    "SMCGains", "LQRGains", "PIDGains",
]
