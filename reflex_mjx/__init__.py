"""reflex_mjx: the Song & Geyer (2013) 3D muscle-reflex walker in JAX / MuJoCo MJX.

Submodules are imported explicitly (``from reflex_mjx import api, sim``); importing
the package itself loads nothing heavy, so that entry points can configure JAX
(e.g. the number of host CPU devices) before it starts.
"""

__version__ = "0.1.0"

__all__ = [
    "api", "bench", "cache", "cli", "constants", "contact", "cost", "delay",
    "distributed", "dynamics", "energy", "gait", "gaitlab", "gradient", "gradient_cmd",
    "human", "joints",
    "kernels", "model", "muscle", "optimize", "params", "plots", "population", "reflex",
    "report", "rigid", "scenario", "sensitivity", "sensitivity_cmd", "sim", "steady",
    "transition", "types", "vec", "video", "views",
]
