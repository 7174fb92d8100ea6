"""Multi-process (multi-host) setup with ``jax.distributed``.

Every process runs the same CMA-ES ask/tell (identical keys, identical state)
and evaluates its slice of the population on its local devices; fitness slices
are all-gathered (``optimize.Optimizer._multihost_generation``). Process 0
writes the run directory.
"""

from __future__ import annotations

import jax


def initialize(coordinator: str, num_processes: int, process_id: int) -> None:
    """Connect this process to the others (call before any JAX computation).

    Args:
      coordinator: "host:port" of process 0.
      num_processes: total number of processes.
      process_id: index of this process in [0, num_processes).
    """
    if not 0 <= process_id < num_processes:
        raise ValueError(f"process id {process_id} not in [0, {num_processes})")
    # CPU collectives (the fitness all-gather on CPU hosts) go through gloo;
    # the setting is ignored by GPU backends. Querying the backend here would
    # initialize it too early, so set it unconditionally.
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.distributed.initialize(coordinator_address=coordinator,
                               num_processes=num_processes, process_id=process_id)


def allgather(tag: str, values: dict, timeout_s: float = 1800.0) -> list[dict]:
    """Exchange small numpy dicts between processes through the coordination
    service's key-value store (no device collectives, so no collective timeouts
    while a slower process is still compiling).

    Args:
      tag: unique name of this exchange (e.g. "gen12").
      values: name -> numpy array of this process.
      timeout_s: how long to wait for the other processes [s].

    Returns:
      The dicts of all processes, in process order.
    """
    import io

    import numpy as np
    from jax._src import distributed as _dist

    client = _dist.global_state.client
    n, pid = jax.process_count(), jax.process_index()
    buf = io.BytesIO()
    np.savez(buf, **{k: np.asarray(v) for k, v in values.items()})
    client.key_value_set_bytes(f"reflex_mjx/{tag}/{pid}", buf.getvalue())
    out = []
    for p in range(n):
        raw = client.blocking_key_value_get_bytes(f"reflex_mjx/{tag}/{p}",
                                                  int(timeout_s * 1000))
        with np.load(io.BytesIO(raw)) as z:
            out.append({k: z[k] for k in z.files})
    return out
