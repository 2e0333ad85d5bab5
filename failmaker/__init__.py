"""FailMaker: find natural failure scenarios of a rule-based player with adversarial MARL."""

from failmaker.envs import make_world
from failmaker.parallel_env import make_env

__version__ = "0.1.0"
__all__ = ["make_env", "make_world", "__version__"]
