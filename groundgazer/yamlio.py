"""YAML file helpers that turn every problem into a one-line error naming the file and field."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from groundgazer.errors import GroundGazerError


def read_yaml_mapping(path: str | Path, error: type[GroundGazerError]) -> dict[str, Any]:
    """Read a YAML file whose top level is a mapping, or raise ``error`` with a one-line reason."""
    path = Path(path)
    if not path.is_file():
        raise error(f"{path}: file not found")
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        first_line = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise error(f"{path}: not valid YAML ({first_line})") from exc
    if not isinstance(data, dict):
        raise error(f"{path}: expected a mapping at the top level, got {type(data).__name__}")
    return data


def write_yaml(path: str | Path, data: dict[str, Any]) -> None:
    """Write a mapping as block-style YAML, atomically (a crash never leaves half a file)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(yaml.safe_dump(data, sort_keys=False, default_flow_style=None), encoding="utf-8")
    tmp.replace(path)


class FieldReader:
    """Typed access to fields of a YAML mapping with errors like ``floor.yaml: markers[2].square: ...``."""

    def __init__(self, data: dict[str, Any], where: str, error: type[GroundGazerError]):
        self.data = data
        self.where = where
        self.error = error

    def fail(self, field: str, message: str) -> GroundGazerError:
        return self.error(f"{self.where}: {field}: {message}")

    def has(self, field: str) -> bool:
        return field in self.data and self.data[field] is not None

    def get(self, field: str, default: Any = ...) -> Any:
        if field not in self.data or self.data[field] is None:
            if default is ...:
                raise self.fail(field, "missing")
            return default
        return self.data[field]

    def number(self, field: str, default: Any = ..., *, positive: bool = False) -> float:
        value = self.get(field, default)
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(field, f"expected a number, got {value!r}")
        if positive and not value > 0:
            raise self.fail(field, f"expected a positive number, got {value!r}")
        return float(value)

    def integer(self, field: str, default: Any = ..., *, positive: bool = False) -> int:
        value = self.get(field, default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(field, f"expected an integer, got {value!r}")
        if positive and value <= 0:
            raise self.fail(field, f"expected a positive integer, got {value!r}")
        return int(value)

    def string(
        self, field: str, default: Any = ..., *, choices: tuple[str, ...] | None = None
    ) -> str:
        value = self.get(field, default)
        if not isinstance(value, str):
            raise self.fail(field, f"expected text, got {value!r}")
        if choices is not None and value not in choices:
            raise self.fail(field, f"expected one of {', '.join(choices)}, got {value!r}")
        return value

    def matrix(self, field: str, shape: tuple[int, ...], default: Any = ...) -> Any:
        import numpy as np

        value = self.get(field, default)
        if value is None:
            return None
        try:
            array = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            raise self.fail(field, f"expected numbers of shape {shape}, got {value!r}") from None
        if array.shape != shape:
            raise self.fail(field, f"expected shape {shape}, got {array.shape}")
        if not np.all(np.isfinite(array)):
            raise self.fail(field, "contains a non-finite number")
        return array

    def section(self, field: str) -> FieldReader:
        value = self.get(field)
        if not isinstance(value, dict):
            raise self.fail(field, f"expected a mapping, got {type(value).__name__}")
        return FieldReader(value, f"{self.where}: {field}", self.error)
