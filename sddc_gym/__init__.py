"""sddc-gym: safe co-design of control and communication over a State-Dependent Dropout Channel.

Importing the package registers the Gymnasium environments ``SDDC-ArmForklift-v0`` (certificate
profile ``proven``, the lifted proof, ``T = 0.015 s``), ``SDDC-ArmForklift-Emulation-v0`` (profile
``proven-emulation``, ``T = 0.005 s``) and ``SDDC-ArmForklift-Paper-v0`` (profile ``paper``,
``T = 0.05 s``), and the factory ladder ``SDDC-Factory-N{n}-v0`` for ``n`` in 2, 4, 8, 16, 32, 64, 128, 256
(the emulation proof) and ``SDDC-Factory-N{n}-v1`` (the same floors under the lifted proof) (docs/factory.md;
the instance of each rung is shipped in ``sddc_gym/data/factory/``).
"""

__version__ = "0.1.0"

# --- Gymnasium registration -------------------------------------------------------------------
# String entry points: registering imports neither the env modules nor numba/SB3.
# No max_episode_steps: an episode is 8 s of simulated time, ceil(8 / T) steps, and the env
# truncates itself at that horizon whatever T is (gym.make(id, T=0.02) gives 400 steps).
# gym.make(id, max_episode_steps=N) is Gymnasium's TimeLimit(N) (it can only shorten an episode);
# gym.make(id, episode_seconds=s) sets the env's own horizon, ceil(s / T) (ArmForkliftEnv, "Episode End").
from gymnasium.envs.registration import register as _register
from gymnasium.envs.registration import registry as _registry

_ENVS = {
    "SDDC-ArmForklift-v0": {},
    "SDDC-ArmForklift-Emulation-v0": {"profile": "proven-emulation"},
    "SDDC-ArmForklift-Paper-v0": {"profile": "paper"},
}
for _id, _kwargs in _ENVS.items():
    if _id not in _registry:
        _register(
            id=_id,
            entry_point="sddc_gym.envs.arm_forklift:ArmForkliftEnv",
            vector_entry_point="sddc_gym.envs.vector:ArmForkliftVectorEnv",
            kwargs=dict(_kwargs),
        )

# The factory ladder (docs/factory.md); the rungs are sddc_gym.factory.RUNGS, repeated here so that
# registering does not import the factory package (a test checks the two agree).
_FACTORY_RUNGS = (2, 4, 8, 16, 32, 64, 128, 256)
_FACTORY_VERSIONS = (0, 1)
for _v in _FACTORY_VERSIONS:
    for _n in _FACTORY_RUNGS:
        _id = f"SDDC-Factory-N{_n}-v{_v}"
        if _id not in _registry:
            _register(
                id=_id,
                entry_point="sddc_gym.factory.env:FactoryEnv",
                vector_entry_point="sddc_gym.factory.env:FactoryVectorEnv",
                kwargs={"rung": _n, "version": _v},
            )
