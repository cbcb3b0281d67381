"""What the Studio's API takes in a request: the job form (a photo and :class:`JobParams`' fields),
a drawing's set-up (a query), and the JSON bodies of the choice and of sending to the robot."""

from __future__ import annotations

import dataclasses
import typing
from typing import TYPE_CHECKING, Annotated, Any

from fastapi import File, UploadFile
from pydantic import BaseModel, ConfigDict, Field, create_model

from .jobs import JobParams, label


class ChooseRequest(BaseModel):
    model_config = ConfigDict(strict=True)  # JSON's own types only: no "2" for 2

    variant: int


class DrawingSetup(BaseModel):
    """The query of a variant's plan and files: the device, paper and orientation to plan for
    (none given: the configured ones), and the drawing's size and margin (lengths with a unit,
    ``200mm``; none: the job's size, the configured margin) or ``fit`` (the largest that fits
    the paper inside the margin)."""

    device: str | None = None
    paper: str | None = None
    orientation: str | None = None
    # issue 30: the size on paper, like `plan -s/--margin/--fit`
    size: str | None = None
    margin: str | None = None
    fit: bool = False

    def given(self) -> tuple[str, ...]:
        """The values given, in that order."""
        values = (self.device, self.paper, self.orientation, self.size, self.margin)
        return tuple(v for v in values if v) + (("fit",) if self.fit else ())

    def query(self) -> dict[str, Any]:
        """The fields given, as the query of the plan (a drawing's status names the set-up
        it was planned for so: ``GET .../plan`` with it is the plan drawn).

        >>> DrawingSetup(device="grbl-servo", paper="a4", fit=True).query()
        {'device': 'grbl-servo', 'paper': 'a4', 'fit': True}
        >>> DrawingSetup().query()
        {}
        """
        return self.model_dump(exclude_defaults=True)


class SendRequest(BaseModel):
    """``POST /api/robot/send``: the job and the variant the confirmation named, the device,
    paper and orientation it was planned for (none: the configured set-up) and the digest of
    the plan it showed (:attr:`~chitrakar.web.planned.PlannedDrawing.digest`), and ``confirm``:
    only JSON ``true`` confirms (strict: not ``"yes"``, not ``1``). The device named is the
    device that draws: the robot, or the Studio's plotter."""

    model_config = ConfigDict(strict=True)

    job: str
    variant: int
    plan: str
    confirm: bool = False
    resume: bool = False  # go on from the last acknowledged vertex of a stopped drawing
    device: str | None = None
    paper: str | None = None
    orientation: str | None = None
    size: str | None = None
    margin: str | None = None
    fit: bool = False

    def setup(self) -> DrawingSetup:
        """The set-up the confirmed plan was made for."""
        return DrawingSetup(
            device=self.device,
            paper=self.paper,
            orientation=self.orientation,
            size=self.size,
            margin=self.margin,
            fit=self.fit,
        )


def _job_form() -> type[BaseModel]:
    """The form model of ``POST /api/jobs``: the photo, then every field of :class:`JobParams`
    with its type, its default and the page's label for a title."""
    hints = typing.get_type_hints(JobParams)
    photo = Annotated[UploadFile, File(description="the photo (JPEG, PNG, WebP, ...)")]
    fields: dict[str, Any] = {
        "photo": (photo, ...),
        **{
            spec.name: (hints[spec.name], Field(spec.default, title=label(spec.name)))
            for spec in dataclasses.fields(JobParams)
        },
    }
    return create_model("JobForm", __config__=ConfigDict(arbitrary_types_allowed=True), **fields)


if TYPE_CHECKING:  # a model made at run time is no type to a checker: its base is
    JobForm = BaseModel
else:
    JobForm = _job_form()


def job_params(form: BaseModel) -> JobParams:
    """The :class:`JobParams` a job form asks for."""
    return JobParams(**form.model_dump(exclude={"photo"}))
