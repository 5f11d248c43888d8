"""sddc-gym: safe co-design of control and communication over a State-Dependent Dropout Channel.

Importing the package registers the Gymnasium environment ``SDDC-ArmForklift-v0``.
"""

__version__ = "0.1.0"

# --- Gymnasium registration (SDDC-ArmForklift-v0) -----------------------------------------------
# String entry points: registering imports neither the env modules nor numba/SB3.
# max_episode_steps = ceil(8 s / T) for the default T = 0.05; the env also truncates itself at
# its own horizon, so a custom T gets the right episode length (see ArmForkliftEnv's docstring).
from gymnasium.envs.registration import register as _register, registry as _registry

if "SDDC-ArmForklift-v0" not in _registry:
    _register(
        id="SDDC-ArmForklift-v0",
        entry_point="sddc_gym.envs.arm_forklift:ArmForkliftEnv",
        vector_entry_point="sddc_gym.envs.vector:ArmForkliftVectorEnv",
        max_episode_steps=160,
    )
