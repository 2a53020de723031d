"""`key=value` command-line arguments checked against a structured (dataclass) schema.

For the small non-Hydra apps (`pursuit-render`, `pursuit-export`): a typo'd key, a wrong type or an
argument that is not `key=value` becomes one `error_cls` line that names it and lists the keys.
Their refusals are printed by `pursuit.front_door`, the one error path of every command (its
helpers are re-exported here for code that imported them from this module).
"""

from __future__ import annotations

from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from pursuit.front_door import (  # noqa: F401  (re-exported)
    OutputError,
    is_pursuit_error,
    one_line,
    os_error_line,
    print_error,
)


def parse_key_values(schema_cls, argv: list[str], error_cls: type[Exception], example: str) -> DictConfig:
    schema = OmegaConf.structured(schema_cls)
    for arg in argv:
        if "=" not in arg or arg.startswith("="):
            raise error_cls(f"argument {arg!r} is not key=value; e.g. {example}")
    try:
        return OmegaConf.merge(schema, OmegaConf.from_dotlist(list(argv)))
    except OmegaConfBaseException as err:
        key = getattr(err, "full_key", None) or "?"
        first = str(err).splitlines()[0]
        raise error_cls(f"bad argument {key}: {first}; keys: {', '.join(schema.keys())}") from None
