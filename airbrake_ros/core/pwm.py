"""The PWM rule of the paper (Hu, Li, Deng 2021, section 2.2).

The controller (PID, MPC) produces one signed output ``u`` in [-1, 1]. The paper states
the rule that turns it into the two solenoid commands: "when the PID output was larger
than 0.1, the supply solenoid valve opened; when the PID output was smaller than -0.1,
the exhaust solenoid valve opened; otherwise, both ... were closed".

The paper does not say how the duty cycle depends on ``u`` beyond the threshold. The
choice made here is the plainest reading, the controller output *is* the duty cycle:

* ``u > deadband``  -> supply duty ``min(u, 1)``, exhaust duty 0;
* ``u < -deadband`` -> supply duty 0, exhaust duty ``min(-u, 1)``;
* otherwise (``|u| <= deadband``, the thresholds themselves included, since the paper
  says *larger than* / *smaller than*) -> both 0.

So the duty jumps from 0 to just above ``deadband`` at the threshold (it is not rescaled to
start from 0), and a command beyond +/-1 saturates at full duty. The two solenoids are
never driven at the same time.
"""

from __future__ import annotations

import math

DEFAULT_DEADBAND = 0.1


def duties_from_u(u: float, deadband: float = DEFAULT_DEADBAND) -> tuple[float, float]:
    """``(supply_duty, exhaust_duty)``, each in [0, 1], for controller output ``u``.

    Raises ValueError if ``u`` or ``deadband`` is not a finite number, or if ``deadband``
    is outside [0, 1).
    """
    try:
        u = float(u)
        deadband = float(deadband)
    except (TypeError, ValueError):
        raise ValueError(f"u and deadband must be numbers, got {u!r}, {deadband!r}") from None
    if not math.isfinite(u):
        raise ValueError(f"controller output u must be finite, got {u!r}")
    if not math.isfinite(deadband) or not 0.0 <= deadband < 1.0:
        raise ValueError(f"deadband must be a finite number in [0, 1), got {deadband!r}")
    if u > deadband:
        return (u if u < 1.0 else 1.0), 0.0
    if u < -deadband:
        return 0.0, (-u if u > -1.0 else 1.0)
    return 0.0, 0.0


def realised_command(u: float, deadband: float = DEFAULT_DEADBAND) -> float:
    """The signed duty the solenoids realise for ``u``: supply duty minus exhaust duty.

    Equal to ``u`` (clamped to [-1, 1]) outside the dead band and 0 inside it. A
    model-based estimator is told this value, not ``u``: a command inside the dead band
    moves no air, and a model told that it did integrates a pilot pressure that does not
    exist.
    """
    supply, exhaust = duties_from_u(u, deadband)
    return supply - exhaust
