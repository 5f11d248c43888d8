"""Co-design oracle (docs/model.md, sections 4-7): globally optimal forklift and power policies under the safety certificate.

Public API::

    from sddc_gym.codesign import CodesignInstance, paper_instance, random_instance, solve, separation

    res = solve(paper_instance(T=0.05))            # fast exact McCormick-LP branch-and-bound
    res = solve(paper_instance(T=0.05), method="ggp")  # the paper's GGP branch-and-bound
"""

from .exact import least_kappa, mdp_optimum
from .instances import paper_instance, random_instance
from .problem import CodesignInstance
from .separation import DesignResult, SeparationResult, separation
from .solver import METHODS, CodesignResult, solve

__all__ = [
    "CodesignInstance",
    "CodesignResult",
    "DesignResult",
    "SeparationResult",
    "METHODS",
    "least_kappa",
    "mdp_optimum",
    "paper_instance",
    "random_instance",
    "separation",
    "solve",
]
