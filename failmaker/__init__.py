"""FailMaker: find natural failure scenarios of a rule-based player with adversarial MARL."""

from failmaker.envs import make_env, make_world

__version__ = "0.1.0"
__all__ = ["make_env", "make_world", "__version__"]
