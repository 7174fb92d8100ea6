"""Shared fixtures of the reflex_mjx test suite (style guide B6).

The suite runs in float32 on CPU. Everything expensive (compiling the MJCF,
reading the parameter table) is session-scoped.

Deviation from B6: ``jax_numpy_rank_promotion`` stays at "allow". The library
deliberately broadcasts (2, 9) per-leg arrays against (9,) muscle constants
(muscle.py module docstring) and (..., 3) points against (3,) plane vectors
(contact.height), so "raise" would reject intended code paths of the pure
modules and of the simulator tests that share this conftest. Axis-alignment
mistakes that implicit broadcasting can hide are caught by value tests instead
(see test_contact.py::test_*_uses_own_normal_load).
"""

from __future__ import annotations

import os

# The suite runs on the lean MJX pipeline, which compiles in half the time of the
# default fused one; the fused pipeline has its own tests (test_rigid.py, the
# rollout comparison in test_sim.py, the shipped gait in test_walk.py).
os.environ.setdefault("REFLEX_MJX_PIPELINE", "lean")

import jax  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from reflex_mjx import contact, model, muscle, params  # noqa: E402


@pytest.fixture(scope="session")
def fast_compile():
    """XLA compile options for tests whose compiled code runs only briefly
    (tens to hundreds of steps): the cheapest backend compile."""
    return {"xla_backend_optimization_level": 0, "xla_llvm_disable_expensive_passes": True}


@pytest.fixture(scope="session")
def key():
    return jax.random.PRNGKey(0)


@pytest.fixture(scope="session")
def mj_model():
    """The shipped MJCF compiled once with MuJoCo C."""
    return model.load_mj_model()


@pytest.fixture(scope="session")
def spec(mj_model):
    return model.make_spec(mj_model)


@pytest.fixture(scope="session")
def param_table():
    """The shipped parameter table (assets/params/geyer_herr_2010.toml)."""
    return params.load_table()


@pytest.fixture(scope="session")
def nominal_vector(param_table):
    """(48,) nominal parameter vector, float64 numpy."""
    return np.asarray(param_table.nominal, np.float64)


@pytest.fixture(scope="session")
def muscle_params():
    """Table II muscle constants (float32)."""
    return muscle.default_params()


@pytest.fixture(scope="session")
def default_params(muscle_params):
    """Alias of ``muscle_params`` (B6 fixture name)."""
    return muscle_params


@pytest.fixture(scope="session")
def contact_params():
    return contact.default_params()
