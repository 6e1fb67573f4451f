"""Field types and the strict base model shared by the device-file schema modules."""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Strict

# Numbers are strict: YAML ints are accepted, strings and booleans are not ('1e-6' without a
# decimal point is a string in YAML 1.1 and must not slip through as a number).
Real = Annotated[float, Strict()]
Vec3 = tuple[Real, Real, Real]


def unit(unit_text: str, **extra) -> dict:
    """json_schema_extra for a field: its SI unit (read by the generated format reference)."""
    return {'unit': unit_text, **extra}


class KeyPathError(ValueError):
    """Problems a model validator found, each as (key path below that model, message)."""

    def __init__(self, problems: list[tuple[tuple, str]]):
        super().__init__('; '.join(f"{'.'.join(map(str, loc))}: {msg}" for loc, msg in problems))
        self.problems = problems


class StrictModel(BaseModel):
    """Unknown keys, NaN and infinity are errors; loaded objects are immutable."""

    model_config = ConfigDict(extra='forbid', frozen=True, populate_by_name=True,
                              allow_inf_nan=False)
