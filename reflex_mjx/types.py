"""PyTree helpers shared by the package.

``struct`` turns a dataclass into a frozen, JAX-registered PyTree: fields are
leaves unless declared with ``static_field()``, in which case they are part of
the tree structure (hashable Python values only).
"""

import dataclasses
from typing import Any

import jax

Array = jax.Array
PRNGKey = jax.Array


def static_field(**kwargs: Any) -> Any:
    """A dataclass field that is static (part of the treedef, not a leaf)."""
    metadata = dict(kwargs.pop("metadata", {}))
    metadata["static"] = True
    return dataclasses.field(metadata=metadata, **kwargs)


def struct(cls: type) -> type:
    """Frozen dataclass registered as a PyTree, with a ``replace`` method."""
    cls = dataclasses.dataclass(frozen=True)(cls)
    data, meta = [], []
    for f in dataclasses.fields(cls):
        (meta if f.metadata.get("static") else data).append(f.name)
    jax.tree_util.register_dataclass(cls, data_fields=data, meta_fields=meta)
    cls.replace = lambda self, **kw: dataclasses.replace(self, **kw)
    return cls
