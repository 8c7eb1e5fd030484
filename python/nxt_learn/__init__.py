"""nxt-learn's run loop as a Gymnasium environment.

``nxt_learn.NxtEnv`` drives the virtual brick (``port="sim"``) or a real NXT over USB or
Bluetooth with the same run loop, links and tasks as the ``nxt-learn`` command line; it is
also registered as ``gymnasium.make("nxt_learn/Wander-v0", ...)``. See docs/python.md.
"""

from ._core import VERSION as __version__
from ._core import is_optimal, task_info
from .env import NxtEnv

__all__ = ["NxtEnv", "is_optimal", "task_info", "__version__"]


def _register():
    try:
        from gymnasium.envs.registration import register, registry
    except ImportError:  # gymnasium is a dependency; without it NxtEnv fails on its own
        return
    if "nxt_learn/Wander-v0" not in registry:
        register(id="nxt_learn/Wander-v0", entry_point="nxt_learn.env:NxtEnv")


_register()
