"""Co-design oracle (docs/model.md, sections 4-7): globally optimal forklift and power policies under the safety certificate.

Public API::

    from sddc_gym.codesign import CodesignInstance, paper_instance, random_instance, solve, separation

    res = solve(paper_instance(T=0.05))                 # method="auto": the fastest certified backend for the size
    res = solve(paper_instance(T=0.05), method="mccormick")  # the project's McCormick-LP spatial branch-and-bound
    res = solve(paper_instance(T=0.05), method="ggp")   # the paper's GGP branch-and-bound
    res = solve(paper_instance(T=0.05), method="scip")  # SCIP's nonconvex QCQP (pyscipopt)
    res = solve(paper_instance(), budget=Budget(5.0))    # the time limit as a Budget (a clock can be injected)
    res.stopped_in                                      # the phase the budget ran out in (None: it never did)
"""

from ..model import CodesignInstance, paper_instance  # the model below the oracle and the env, re-exported
from .budget import Budget
from .exact import least_kappa, mdp_optimum
from .instances import random_instance
from .separation import DesignResult, SeparationResult, separation
from .solver import AUTO_RULE, METHODS, SOLVE_METHODS, CodesignResult, choose_method, solve

__all__ = [
    "Budget",
    "CodesignInstance",
    "CodesignResult",
    "DesignResult",
    "SeparationResult",
    "AUTO_RULE",
    "METHODS",
    "SOLVE_METHODS",
    "choose_method",
    "least_kappa",
    "mdp_optimum",
    "paper_instance",
    "random_instance",
    "separation",
    "solve",
]
