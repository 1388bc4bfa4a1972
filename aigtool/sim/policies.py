"""Foothold policies of the closed-loop simulator: what the robot maps with and where it steps.

A policy is a map source and a decision rule (docs/simulator.md, "Closed loop"):

========  ============================================  =========================================
name      map the decision is made on                   foothold carried out
========  ============================================  =========================================
aig       the pipeline on everything the robot measures  the decision of Alg. 2 (eq. 4-6) with the
                                                        configuration's ``footholds.k_l`` (default
                                                        ``"edge"``: the edge margin,
                                                        docs/footholds.md; beyond the paper)
paper     the same                                      eq. 5 as published (``k_l = "paper"``)
edge      the same                                      Alg. 2 with the edge margin whatever the
                                                        configuration (``k_l = "edge"``)
feet      the pipeline on the foot contacts only (the   the decision of Alg. 2 on that map
          head's laser and IR are not recorded)
blind     the pipeline as ``aig`` (the log is the same)  the nominal foothold P_v, the ground
                                                        expected at the lift height; no scans
========  ============================================  =========================================

``aigtool build`` of a policy's log reproduces its decisions with the same configuration (for
``paper``: ``footholds.k_l = "paper"``).

The map models of docs/models.md are policies too (``logodds``, ``vfh``, ``kalman``,
``constant``): the pipeline on everything the robot measures with that cell model instead of the
AIG, and the decision of Alg. 2 on its map; ``aigtool build --model NAME`` of such a log
reproduces its decisions.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["POLICIES", "Policy", "parse_policies"]


@dataclass(frozen=True)
class Policy:
    """One policy.

    Attributes
    ----------
    name : str
    ranges : bool
        The head's laser and IR are recorded and mapped (False: the foot contacts only).
    decision : {"alg2", "nominal"}
        Step to the decision of Alg. 2, or to the nominal position at the lift height.
    scans : bool
        Scan requests are honoured (the head scans L and the leg decides again).
    k_l : str or None
        The eq. 5 weighting; None: the configuration's ``footholds.k_l``.
    model : str
        The cell model the map is built with (``aig`` or a baseline of docs/models.md).
    """

    name: str
    ranges: bool
    decision: str
    scans: bool
    k_l: str | None = None  # the eq. 5 weighting; None: the configuration's footholds.k_l
    model: str = "aig"      # the cell model of the map (docs/models.md)


POLICIES: dict[str, Policy] = {
    "aig": Policy("aig", ranges=True, decision="alg2", scans=True),
    "paper": Policy("paper", ranges=True, decision="alg2", scans=True, k_l="paper"),
    "feet": Policy("feet", ranges=False, decision="alg2", scans=False),
    "blind": Policy("blind", ranges=True, decision="nominal", scans=False),
    "edge": Policy("edge", ranges=True, decision="alg2", scans=True, k_l="edge"),
    **{m: Policy(m, ranges=True, decision="alg2", scans=True, model=m)
       for m in ("logodds", "vfh", "kalman", "constant")},
}
"""The known policies by name."""


def parse_policies(text: str) -> tuple[Policy, ...]:
    """Return the policies of a comma list such as ``"aig,blind"``.

    Raises
    ------
    ValueError
        An empty list, an unknown name (the message lists the known ones) or a repeated one.
    """
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise ValueError("give at least one policy")
    unknown = [n for n in names if n not in POLICIES]
    if unknown:
        raise ValueError(f"unknown policy {', '.join(unknown)}; expected a comma list of "
                         f"{', '.join(POLICIES)}")
    if len(set(names)) != len(names):
        raise ValueError(f"a policy repeats in {text!r}")
    return tuple(POLICIES[n] for n in names)
