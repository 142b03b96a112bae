"""The shapes of the REST API under ``/api/v1``: the request body of ``POST /sweeps`` (:class:`SweepIn`),
the response models, and the one error shape with its messages.

Every error is a JSON body :class:`ErrorOut`: ``message`` (one line naming the field and its allowed
range) and ``detail`` (the same, or for a 422 the list of ``{loc, msg, type}``).  The web submit form
validates its body with :class:`SweepIn` too and says the same messages (:func:`validation_message`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Annotated, Any, Literal, Union

from fastapi.responses import JSONResponse
from fraglab.engine.run.sweepgrid import MAX_GRID_VALUES, refuse_repeated
from fraglab.engine.spec import H_BOUND, SEED_LIMIT, V0_BOUND, ControlSpec, ImpactSpec, MaterialSpec, SampleSpec
from pydantic import BaseModel, ConfigDict, Field, GetCoreSchemaHandler, field_validator
from pydantic_core import core_schema

API_PREFIX = "/api/v1"

Scalar = Union[bool, int, float, str, None]
#: the parts of a realisation's spec that a sweep overrides, and the engine's dataclass of each
PART_SPECS = {"sample": SampleSpec, "material": MaterialSpec, "impact": ImpactSpec, "control": ControlSpec}
#: the realisation's fields that a sweep sets through its grid, by the request field that holds them
GRID_FIELDS = {"sample.H": "thicknesses", "impact.v0": "velocities"}


@dataclass(frozen=True)
class PartOverrides:
    """The overrides of one part of the realisation spec (``sample``, ...): an object whose keys are
    the fields of the part's engine dataclass (:data:`PART_SPECS`) but those the grid sets, each a
    :data:`Scalar`, and no other key (``additionalProperties: false``, as ``extra="forbid"`` gives
    a model).  The values are checked by the engine (:meth:`fraglab.engine.spec.RealisationSpec.validate`)."""

    part: str

    def _grid_fields(self) -> dict[str, str]:
        """The part's fields that the grid sets -> the request field that holds them."""
        return {f.split(".")[1]: grid for f, grid in GRID_FIELDS.items() if f.startswith(self.part + ".")}

    def _not_the_grid(self, value):
        """A field the grid sets is refused with where it comes from (not as merely unknown)."""
        for key, grid in self._grid_fields().items():
            if isinstance(value, dict) and key in value:
                raise ValueError(f"{self.part}.{key} comes from {grid}: it is not an override")
        return value

    def __get_pydantic_core_schema__(self, source: Any, handler: GetCoreSchemaHandler) -> core_schema.CoreSchema:
        value = handler.generate_schema(Scalar)
        keys = [f.name for f in dataclasses.fields(PART_SPECS[self.part]) if f.name not in self._grid_fields()]
        fields = {k: core_schema.typed_dict_field(value, required=False) for k in keys}
        shape = core_schema.typed_dict_schema(
            fields, extra_behavior="forbid", total=False, cls_name=f"{self.part.title()}Overrides"
        )
        return core_schema.no_info_before_validator_function(self._not_the_grid, shape)


SampleOverrides = Annotated[dict[str, Scalar], PartOverrides("sample"), Field(default_factory=dict)]
MaterialOverrides = Annotated[dict[str, Scalar], PartOverrides("material"), Field(default_factory=dict)]
ImpactOverrides = Annotated[dict[str, Scalar], PartOverrides("impact"), Field(default_factory=dict)]
ControlOverrides = Annotated[dict[str, Scalar], PartOverrides("control"), Field(default_factory=dict)]


def _bound(b) -> dict[str, float]:
    """pydantic Field constraints of an engine :class:`~fraglab.engine.spec.Bound`."""
    return {("gt" if b.lo_open else "ge"): b.lo, ("lt" if b.hi_open else "le"): b.hi}


#: the grid lists refuse a repeated value (``SweepIn._distinct``): the schema says so. JSON Schema compares
#: numbers by value, so 3 and 3.0 are one item there as they are for the API.
UNIQUE_ITEMS = {"uniqueItems": True}


class SweepIn(BaseModel):
    """Body of ``POST /sweeps``: a grid of thicknesses x velocities with realisations per point."""

    model_config = ConfigDict(extra="forbid")

    # strict: a JSON number only (3 or 3.0), never "3" or true
    # the bounds are those of fraglab.engine.spec (H_BOUND, V0_BOUND, SEED_LIMIT), the lengths
    # fraglab.engine.run.sweepgrid's MAX_GRID_VALUES
    thicknesses: Annotated[
        list[Annotated[float, Field(**_bound(H_BOUND), allow_inf_nan=False, strict=True)]],
        Field(min_length=1, max_length=MAX_GRID_VALUES, json_schema_extra=UNIQUE_ITEMS),
    ] = Field(description=f"plate thicknesses H in <d> (each {H_BOUND.text(unit=False)} and not above sample.L)")
    velocities: Annotated[
        list[Annotated[float, Field(**_bound(V0_BOUND), allow_inf_nan=False, strict=True)]],
        Field(min_length=1, max_length=MAX_GRID_VALUES, json_schema_extra=UNIQUE_ITEMS),
    ] = Field(description=f"impact velocities v0 in units of the sound speed c (each {V0_BOUND.text(unit=False)})")
    realisations: int = Field(ge=1, le=1_000_000, strict=True, description="realisations per (H, v0) point")
    seed: int = Field(0, ge=0, lt=SEED_LIMIT, strict=True, description="sweep seed")
    sample: SampleOverrides
    material: MaterialOverrides
    impact: ImpactOverrides
    control: ControlOverrides
    priority: int = Field(0, ge=-100, le=100, strict=True, description="larger runs first")
    name: str = Field("", max_length=200)

    @field_validator("thicknesses", "velocities")
    @classmethod
    def _distinct(cls, values: list[float], info) -> list[float]:
        """A grid value given twice is refused (a sweep point is one (H, v0) pair)."""
        refuse_repeated(values, info.field_name)
        return values


class HealthOut(BaseModel):
    """``GET /health``: ``ok`` (200), or ``degraded`` (503) with the reasons in ``problems``."""

    status: str
    problems: list[str]
    version: str
    model_version: str
    schema_version: int
    sweeps: int | None
    tasks: dict[str, int]
    workers: int
    executor: dict[str, Any]
    store: dict[str, Any]


class SweepCreated(BaseModel):
    id: str
    created: bool
    n_tasks: int
    state: str
    counts: dict[str, int]
    url: str


class ErrorItem(BaseModel):
    """One entry of a 422's ``detail``: where (``loc``), what (``msg``) and pydantic's ``type``."""

    loc: list[str | int]
    msg: str
    type: str
    ctx: dict[str, Any] | None = None


class ErrorOut(BaseModel):
    """The body of every error answer (4xx and 5xx, the exception handlers and the middleware alike):
    ``message`` is one line; ``detail`` is the same text, or for a 422 the list of every problem."""

    detail: str | list[ErrorItem]
    message: str


class ExportPending(BaseModel):
    """``202`` of ``GET /sweeps/{id}/results.h5``: the export is being written; retry after ``Retry-After`` s."""

    state: Literal["exporting"]
    id: str
    n_results: int
    detail: str
    message: str


def error_response(status: int, msg: str, headers: dict[str, str] | None = None) -> JSONResponse:
    """An :class:`ErrorOut` answer whose ``detail`` is its ``message``."""
    return JSONResponse(status_code=status, content={"detail": msg, "message": msg}, headers=headers)


def field_error(field: str | None, msg: str, typ: str = "value_error") -> dict:
    """The :class:`ErrorOut` content of a 422-like refusal about one request field (``body``: the whole)."""
    detail = [{"loc": ["body", *field.split(".")] if field and field != "body" else ["body"], "msg": msg, "type": typ}]
    return {"detail": detail, "message": msg}


def validation_message(errors) -> tuple[list[dict], str]:
    """``(detail, message)`` of a 422 from pydantic's error list: the message names the
    first field and its rule (``thicknesses.0: Input should be greater than or equal to 2``).
    Shared by the API and the web submit form, so both say the same."""
    detail = []
    for e in errors:
        item: dict[str, Any] = {
            "loc": list(e.get("loc", ())),
            "msg": str(e.get("msg", "")),
            "type": str(e.get("type", "")),
        }
        ctx = e.get("ctx")
        if ctx:
            item["ctx"] = {
                k: (v if isinstance(v, (int, float, str, bool)) or v is None else str(v)) for k, v in ctx.items()
            }
        detail.append(item)
    first = detail[0] if detail else {"loc": [], "msg": "invalid request"}
    loc = ".".join(str(x) for x in first["loc"] if x != "body") or "body"
    if first.get("type") == "json_invalid":
        loc = "body"
    n = len(detail)
    more = f" (and {n - 1} more)" if n > 1 else ""
    return detail, f"{loc}: {first['msg']}{more}"


class RemovedOut(BaseModel):
    """What a deletion took out of the store: the sweep, its tasks, and the results (with their
    bytes) that no other sweep refers to."""

    sweeps: int
    tasks: int
    results: int
    bytes: int


class UserUsage(BaseModel):
    """One owner's share of the store: sweeps, open (queued + running) tasks, and the stored
    results its sweeps refer to (a result two users share counts for both)."""

    owner: str
    sweeps: int
    open_tasks: int
    results: int
    bytes: int


class UsageOut(BaseModel):
    users: list[UserUsage]
    max_queued_tasks: int  # the quota on open tasks over all users
    max_queued_per_user: int  # the quota on one user's open tasks
