"""One actuator through the multi-actuator path: a single-actuator loop as a :class:`Problem`,
and a DO of either path in the other path's form.

The single-actuator loop that runs (:class:`dobgen.loop.running.Loop`: the continuous plant
P, its ZOH model at fs, the discrete outer loop ``C_d`` (y_m -> u_C), ``delay`` samples of
computation delay, the DO's output subtracted: ``u = u_C - u_DO``) is the multi-actuator
loop with

* one actuator, the continuous plant P as a state space;
* the controller ``-C_d`` from the error ``e = -y_m`` (so that ``v = C_d y_m``);
* m = 1 and ``n_fine`` = 1 (no multirate, the noise held over the sample period, as the
  single-actuator loop's plant-input disturbance is), the "filter" a pure delay of
  ``delay`` samples (a unit gain for delay 0): the command is held into the plant;
* a white plant-input disturbance of standard deviation ``w_std`` at the actuator and a
  white measurement noise of standard deviation ``n_std`` at the output (the single-actuator
  PES objective's ``convex.sensor_noise``), no RRO.

The error group the multi-actuator design minimizes is then ``e = -(y + n)``, whose variance
is the single-actuator PES objective ``w_std^2 ||T_yw||^2 + n_std^2 ||T_ym n||^2`` (the two
sources are independent).  The DOs correspond by ``inj = -u_DO``: a single-actuator DO K
(y_m -> u_DO) is the multi-actuator DO ``inj = K e`` (no command input), and a
multi-actuator DO (inputs e and the total command ``v_tot = C_d y_m + inj``) is the
single-actuator DO of :func:`siso_do`, which carries its own copy of ``C_d``.
"""

from __future__ import annotations

import numpy as np

from dobgen.errors import DesignError
from dobgen.lti import StateSpace
from dobgen.multi.problem import Case, NoiseSource, Problem
from dobgen.multi.ssact import StateSpaceActuator

__all__ = ["problem_from_loop", "siso_do", "multi_do", "ACTUATOR"]

#: the name of the one actuator of :func:`problem_from_loop`
ACTUATOR = "u"


def _static(gain: float, dt: float = 0.0) -> StateSpace:
    return StateSpace(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), [[gain]], dt)


def problem_from_loop(loop, w_std: float = 1.0, n_std: float = 0.0, name: str = "") -> Problem:
    """The n = 1 :class:`Problem` of a single-actuator loop (see the module docstring).

    Parameters
    ----------
    loop : dobgen.loop.running.Loop
        The loop that runs (white plant-input disturbance: ``loop.shaping`` None).
    w_std, n_std : float
        Standard deviations of the plant-input disturbance and of the measurement noise.
    name : str
        The problem's name.

    Returns
    -------
    Problem
    """
    if loop.shaping is not None:
        raise DesignError(
            "a shaped plant-input disturbance (a discrete filter) has no exact equivalent in "
            "the multi-actuator noise model (continuous filters at the fine period): use white"
        )
    ts, C = loop.dt, loop.C_d
    ctrl = StateSpace(C.A, C.B, -C.C, -C.D, ts)
    if loop.delay == 0:
        filt = _static(1.0, ts)
    elif loop.delay == 1:
        filt = StateSpace([[0.0]], [[1.0]], [[1.0]], [[0.0]], ts)
    else:
        raise DesignError(f"a delay of 0 or 1 sample is supported (got {loop.delay})")
    amp = float(np.sqrt(12.0))  # a uniform sequence in [-amp/2, amp/2] has unit variance
    noises = [NoiseSource("w", _static(float(w_std)), ACTUATOR, amp)]
    if n_std > 0:
        noises.append(NoiseSource("n", _static(float(n_std)), "output", amp))
    return Problem(
        (StateSpaceActuator(ACTUATOR, loop.plant.P),),
        (ctrl,),
        (filt,),
        ts,
        1,
        1,
        (Case("nominal", ((1.0, 1.0, 1.0),)),),
        tuple(noises),
        np.zeros(1),
        1.0,
        0,
        {"name": name, "design": {}, "targets": {}},
    )


def siso_do(p: Problem, do: StateSpace) -> StateSpace:
    """The single-actuator DO (y_m -> u_DO) of a multi-actuator DO of the n = 1 problem ``p``
    of :func:`problem_from_loop` (``inj = do([e; v_tot])``, ``v_tot = C_d y_m + inj``,
    ``u_DO = -inj``, ``e = -y_m``; the DO has no feedthrough from ``v_tot``)."""
    if p.n != 1 or do.shape != (1, 2):
        raise DesignError(f"siso_do: a one-actuator DO expected (got {do.shape})")
    if do.D[0, 1] != 0:
        raise DesignError("siso_do: the DO must have no feedthrough from the command")
    c = p.controllers[0]  # v = c e = -c y_m
    Ac, Bc, Cc, Dc = c.A, -c.B, c.C, -c.D  # the outer loop from y_m: u_C = Cc xc + Dc y_m
    Aq, Bqe, Bqv, Cq, Dqe = do.A, do.B[:, :1], do.B[:, 1:], do.C, do.D[:, :1]
    nq, nc = do.n, c.n
    A = np.block([[Aq + Bqv @ Cq, Bqv @ Cc], [np.zeros((nc, nq)), Ac]])
    B = np.vstack([-Bqe + Bqv @ (Dc - Dqe), Bc])
    C = np.hstack([-Cq, np.zeros((1, nc))])
    return StateSpace(A, B, C, Dqe, do.dt)


def multi_do(K: StateSpace) -> StateSpace:
    """The multi-actuator DO (inputs [e, v_tot], output inj) of a single-actuator DO K
    (y_m -> u_DO): ``inj = -u_DO = -K y_m = K e``, no command input."""
    if K.shape != (1, 1):
        raise DesignError(f"multi_do: a single-input single-output DO expected (got {K.shape})")
    return StateSpace(
        K.A, np.hstack([K.B, np.zeros((K.n, 1))]), K.C, np.hstack([K.D, [[0.0]]]), K.dt
    )
