"""fistd: learn where to touch. The FIST-D tactile exploration environment, Rust inside.

Importing the package registers ``fistd/TactileExplore-v0`` with Gymnasium.
"""

from fistd import grasp, objects
from fistd._core import __version__
from fistd.envs.tactile_explore import TactileExploreEnv
from fistd.recognition import Recognizer
from fistd.surface import GPIS, UGPIS, GaussianProcess
from fistd.vector import TactileExploreVectorEnv

__all__ = [
    "GPIS",
    "UGPIS",
    "GaussianProcess",
    "Recognizer",
    "TactileExploreEnv",
    "TactileExploreVectorEnv",
    "__version__",
    "grasp",
    "objects",
]


def _register() -> None:
    import gymnasium

    if "fistd/TactileExplore-v0" not in gymnasium.registry:
        gymnasium.register(
            id="fistd/TactileExplore-v0",
            entry_point="fistd.envs.tactile_explore:TactileExploreEnv",
            vector_entry_point="fistd.vector:TactileExploreVectorEnv",
        )


_register()
