"""The loop that runs as python-control systems, in python-control's negative-feedback convention.

Sign convention (every system here): the plant input is ``u = u_C - u_DO + w`` with
``u_C = C y`` and ``u_DO = K y`` applied ``delay`` samples later, so the controller that
runs is ``C - K`` and it carries the minus sign of the feedback itself (``C`` has it).  The
open loop of python-control's negative feedback is therefore::

    L = -P (C - K) z^-delay          (input "e", output "y")

so that ``control.feedback(L)`` is the complementary sensitivity T = L / (1 + L) of the loop
that runs, S = 1 / (1 + L) (its peak is dobgen's Ms) and PS = P / (1 + L) maps a plant-input
disturbance ``w`` to the PES ``y`` (its H2 norm squared is dobgen's PES variance under unit
white noise).  ``control.stability_margins(L, method="frd")`` gives dobgen's gain margin and
phase margin (at the worst gain crossover); python-control's default polynomial method for
discrete systems can accept roots off the unit circle near a lightly damped mode and report
crossovers where ``|L|`` is not 1 (on the HDD examples: the 8.5 kHz resonance aliased to
2180 Hz).  ``Design.controller_ss()`` is ``C`` itself (u_C = C y), so ``feedback(P * C)`` is
*not* this loop: ``feedback(-P * C)`` is.
"""

from __future__ import annotations

from dataclasses import dataclass

from dobgen.interop import python_control, to_control
from dobgen.loop.outer import loop_gain
from dobgen.loop.running import Loop
from dobgen.lti import StateSpace

__all__ = ["DesignLoop", "LoopSystems", "loop_systems"]


@dataclass(frozen=True, eq=False)
class LoopSystems:
    """The loop that runs as ``control.StateSpace`` systems (discrete, dt = 1 / fs).

    Sign convention: ``L = -P (C - K) z^-delay`` is the open loop of negative feedback
    (python-control's ``feedback(L)`` closes it), so ``S = 1 / (1 + L)``, ``T = L / (1 + L)``
    and ``PS = P / (1 + L)``.

    Attributes
    ----------
    L : control.StateSpace
        Open loop, input ``e`` (the error r - y), output ``y``.
    S : control.StateSpace
        Sensitivity, input ``r``, output ``e``; its peak is Ms.
    T : control.StateSpace
        Complementary sensitivity ``control.feedback(L)``, input ``r``, output ``y``.
    PS : control.StateSpace
        Plant-input disturbance ``w`` to the PES ``y``; ``||PS||_2^2`` is the PES variance
        under unit white noise.
    with_do : bool
        Whether the DO is in the loop.
    """

    L: object
    S: object
    T: object
    PS: object
    with_do: bool

    def as_dict(self) -> dict:
        """``{"L": ..., "S": ..., "T": ..., "PS": ...}``."""
        return {"L": self.L, "S": self.S, "T": self.T, "PS": self.PS}


def loop_systems(loop: Loop, K_d: StateSpace | None, name: str = "loop") -> LoopSystems:
    """The loop that runs with the discrete DO ``K_d`` (None: the outer loop alone).

    Sign convention: ``L = -P (C - K) z^-delay`` (negative feedback, python-control's
    ``feedback(L)`` is T).  Needs python-control (``dobgen[control]``).

    Parameters
    ----------
    loop : dobgen.loop.running.Loop
    K_d : dobgen.lti.StateSpace or None
        The discrete DO (y -> u_DO; the plant input is u_C - u_DO).
    name : str
        Prefix of the system names (``"<name>: L with DO"``).

    Returns
    -------
    LoopSystems
    """
    control = python_control()
    tag = "with DO" if K_d is not None else "without DO"
    Cu = loop.controller(K_d)
    L0 = to_control(loop_gain(loop.P_d, Cu))
    dt = L0.dt

    def named(sys, inp: str, out: str, what: str):
        return control.ss(
            sys.A, sys.B, sys.C, sys.D, dt, inputs=inp, outputs=out, name=f"{name}: {what} {tag}"
        )

    L = named(L0, "e", "y", "L")
    one = control.ss([], [], [], [[1.0]], dt)
    S = named(control.feedback(one, L), "r", "e", "S")
    T = named(control.feedback(L, 1), "r", "y", "T")
    # y = P w + P Cu y: the disturbance path closed by the same controller that runs
    PS = control.feedback(to_control(loop.P_d), to_control(Cu), sign=1)
    return LoopSystems(L, S, T, named(PS, "w", "y", "PS"), K_d is not None)


@dataclass(frozen=True, eq=False)
class DesignLoop(Loop):
    """A design's loop that runs: the :class:`~dobgen.loop.running.Loop` (attributes ``P_d``,
    ``C_d``, ``delay``, ... are the loop without the DO) and, called, the loop with the
    design's DO as python-control systems.

    Sign convention: ``d.loop().L = -P (C - K) z^-delay``, python-control's negative feedback
    (``control.feedback(d.loop().L)`` is T; see :mod:`dobgen.pipeline.control_loop`).
    """

    K_d: StateSpace | None = None
    name: str = "loop"

    @classmethod
    def of(cls, loop: Loop, K_d: StateSpace, name: str) -> DesignLoop:
        """The loop ``loop`` carrying the design's DO ``K_d``."""
        return cls(
            loop.plant, loop.outer, loop.P_d, loop.C_d, loop.delay, loop.fs, loop.shaping, K_d, name
        )

    def __call__(self, with_do: bool = True) -> LoopSystems:
        """The loop that runs as python-control systems.

        Parameters
        ----------
        with_do : bool
            With the design's DO (default) or the outer loop alone.

        Returns
        -------
        LoopSystems
            ``L`` (negative-feedback open loop, ``L = -P (C - K) z^-delay``), ``S``, ``T``,
            ``PS`` as ``control.StateSpace`` with named signals.
        """
        return loop_systems(self, self.K_d if with_do else None, self.name)
