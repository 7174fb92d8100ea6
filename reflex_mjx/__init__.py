"""reflex_mjx: the Song & Geyer (2013) 3D muscle-reflex walker in JAX / MuJoCo MJX.

Submodules are imported explicitly (``from reflex_mjx import api, sim``); importing
the package itself loads nothing heavy, so that entry points can configure JAX
(e.g. the number of host CPU devices) before it starts.
"""

__version__ = "0.1.0"

__all__ = [
    "api", "bench", "cli", "constants", "contact", "cost", "delay", "distributed",
    "energy", "gait", "joints", "model", "muscle", "optimize", "params", "plots",
    "reflex", "report", "sensitivity", "sim", "steady", "types",
]
