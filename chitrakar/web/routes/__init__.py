"""The Studio's routes, one :class:`fastapi.APIRouter` per area: the page and what the server
offers (:mod:`~chitrakar.web.routes.page`), jobs and their photos
(:mod:`~chitrakar.web.routes.jobs`), variants, the choice and their drawings
(:mod:`~chitrakar.web.routes.variants`), their time-lapses
(:mod:`~chitrakar.web.routes.timelapse`), the robot (:mod:`~chitrakar.web.routes.robot`) and the
camera (:mod:`~chitrakar.web.routes.camera`).

Routes that do real work are plain ``def`` functions, which FastAPI runs in its thread pool,
so the event loop only ever waits; the portraits themselves are made in job processes. Job
ids are server-made and checked against :data:`~chitrakar.web.store.JOB_ID` on every route; no
route takes a path from the request.
"""

from __future__ import annotations

#: Variant files and photos never change once written.
IMMUTABLE = {"Cache-Control": "private, max-age=86400, immutable"}
