"""raukf-gym: RAUKF attitude estimation for a nanosatellite, as a Gymnasium environment.

Importing the package registers ``raukf_gym/RAUKF-v2`` and ``raukf_gym/RAUKFPaper-v2``.
"""

__version__ = "0.1.0"

from raukf_gym.envs import register_envs as _register_envs

_register_envs()
