"""Multi-actuator, multirate loops with one position measurement: sums-of-modes plants, the
exact lifted loop at the PES rate, its figures of merit, a time simulation with the IEEJ
benchmark's structure, and a convex (Youla) DO with a Q of n outputs."""

from dobgen.multi.benchmark import hdd_dual_stage
from dobgen.multi.figures import Figures, loop_figures
from dobgen.multi.modal import ModalActuator, ModeTable
from dobgen.multi.multirate import Lifted, lift_loop, lift_plant
from dobgen.multi.problem import Case, NoiseSource, Problem

__all__ = [
    "hdd_dual_stage",
    "Figures",
    "loop_figures",
    "ModalActuator",
    "ModeTable",
    "Lifted",
    "lift_loop",
    "lift_plant",
    "Case",
    "NoiseSource",
    "Problem",
]
