"""The partial derivatives of an FMU's outputs with respect to its inputs (fmi2GetDirectionalDerivative).

For an :class:`fmu_kit.slave.FmuSlave` at its current state and inputs,
``J[i][j] = d(output i)/d(input j)`` of the outputs as ``compute_outputs``
gives them at a communication point (the direct feedthrough; the states are
held).  Each entry comes from one of three places:

- 0 where the output does not depend on the input directly
  (``Variable.depends_on``, the ModelStructure of the model description);
- the shell's ``analytic_derivatives()``, for the entries it has a derivative
  of the physics for;
- otherwise a central difference of the shell's own ``compute_outputs``,
  ``(y(u_j + h) - y(u_j - h)) / 2h`` with ``h = eps^(1/3) max(|u_j|, nominal_j)``
  (``Variable.nominal``, FMI's default 1 in the input's SI unit), which
  balances the truncation error ``h^2 y'''/6`` against the rounding error
  ``eps |y| / h``: a relative error of about 1e-10 where ``y`` is smooth on
  the scale of ``h`` and computed without cancellation (about 1e-6 measured
  for TrackModule's ``e_y = (v_x - v_belt)/omega_z`` at a slip of 1 mm/s);
  at a kink, the mean of the one-sided slopes.  The physics is evaluated up
  to ``h`` beyond an input's declared bounds.  One difference of each input
  gives the column of every output.

The differences set the input in the slave's value list and restore it; the
outputs the slave stores are not touched (:class:`fmu_kit.slave.FmuSlave`
then computes its outputs again before it reads them or steps, so that
whatever a shell's ``compute_outputs`` keeps for the next step is that of
the inputs really set).
"""

from __future__ import annotations

import sys
from typing import Callable, Dict, FrozenSet, List, Mapping, Sequence, Tuple

STEP_FACTOR = sys.float_info.epsilon ** (1.0 / 3.0)
"""h / max(|u|, nominal) of the central differences (6.1e-6)."""


def difference_step(value: float, nominal: float) -> float:
    """The step ``h`` of the central difference at the input value ``value`` of nominal size ``nominal``."""
    return STEP_FACTOR * max(abs(value), nominal)


def central_difference(compute_outputs: Callable[[], Sequence[float]], values: List, vr: int,
                       nominal: float) -> List[float]:
    """``d(output)/d(input vr)`` of every output (in the order of ``compute_outputs``) by a central difference.

    ``values`` is the slave's value list, which ``compute_outputs`` reads;
    the input's value is restored, also when ``compute_outputs`` raises.
    """
    value = values[vr]
    h = difference_step(value, nominal)
    up, down = value + h, value - h
    try:
        values[vr] = up
        above = compute_outputs()
        values[vr] = down
        below = compute_outputs()
    finally:
        values[vr] = value
    width = up - down  # the step as represented, not 2h
    return [(a - b) / width for a, b in zip(above, below)]


def directional_derivative(variables: Sequence, direct_inputs: Sequence[FrozenSet[int]],
                           output_position: Mapping[int, int],
                           analytic_derivatives: Callable[[], Mapping[Tuple[str, str], float]],
                           difference: Callable[[int], List[float]], unknowns: Sequence[int],
                           knowns: Sequence[int], seeds: Sequence[float]) -> List[float]:
    """``J seeds`` for the outputs ``unknowns`` and the inputs ``knowns`` (value references, checked before).

    ``direct_inputs[vr]`` are the inputs output ``vr`` depends on directly,
    ``output_position[vr]`` its place in a column of ``difference(input vr)``.
    The analytic derivatives are asked for once, and only if some requested
    output depends on some seeded input; a difference is made once per input
    that an entry without an analytic derivative needs.
    """
    active = [(vr, seed) for vr, seed in zip(knowns, seeds) if seed != 0.0]
    needed = [(u, [(k, seed) for k, seed in active if k in direct_inputs[u]]) for u in unknowns]
    analytic = analytic_derivatives() if any(terms for _, terms in needed) else {}
    columns: Dict[int, List[float]] = {}
    result = []
    for u, terms in needed:
        total = 0.0
        for k, seed in terms:
            value = analytic.get((variables[u].name, variables[k].name))
            if value is None:
                if k not in columns:
                    columns[k] = difference(k)
                value = columns[k][output_position[u]]
            total += value * seed
        result.append(total)
    return result
