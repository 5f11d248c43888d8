"""The model below its two users (docs/model.md, sections 1-5 and 7): the co-design instance and the paper's instance.

The environment (:mod:`sddc_gym.envs`) and the oracle (:mod:`sddc_gym.codesign`) both import it;
it imports neither of them. An instance bundles the forklift MDP, the channel, ``lambda``,
``alpha``, the interval ``T`` and the certificate settings (constants, norm, bound level, safe
radius), and reads and writes the instance file of docs/model.md, section 7::

    from sddc_gym.model import CodesignInstance, paper_instance

    inst = paper_instance(T=0.02)                     # profile "proven" at T = 0.02 s
    inst = CodesignInstance.from_json("instance.json")
"""

from .instance import ALPHA_MAX, CodesignInstance
from .paper import paper_instance

__all__ = ["ALPHA_MAX", "CodesignInstance", "paper_instance"]
