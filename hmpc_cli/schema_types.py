"""The schema's building blocks, shared by ``config`` (the scenario) and ``mpc_config`` (the MPCs'
sections): strict models and the list and gain types."""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field

Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]
Gains3 = Annotated[list[Annotated[float, Field(ge=0)]], Field(min_length=3, max_length=3)]
NonNegList = list[Annotated[float, Field(ge=0)]]
PosList = list[Annotated[float, Field(gt=0)]]


class _Strict(BaseModel):
    """Strict types: a bool is not a number, "12" is not 12 and 10.0 is not a horizon (an int where a
    float is expected is fine)."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False, strict=True)


PerJoint = Annotated[float, Field(ge=0)] | list[Annotated[float, Field(ge=0)]]
