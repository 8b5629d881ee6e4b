"""``GET /api/health``: is this server able to serve participants? (Docker's HEALTHCHECK.)

Healthy means the database answers a query within its timeout and is at the newest migration.
The learning engine is reported too (``starting`` while its scene is being built after a start,
``ready`` once built) but does not make the server unhealthy: the first rating builds it anyway.
"""

from __future__ import annotations

import logging
from functools import lru_cache
from typing import Literal

from fastapi import APIRouter, Request
from fastapi.responses import JSONResponse
from pydantic import BaseModel, Field
from sqlalchemy import text

from server.core.schemas import ErrorOut

log = logging.getLogger(__name__)

router = APIRouter(prefix="/api", tags=["health"])


class HealthOut(BaseModel):
    """The server is up and its database answers."""

    status: Literal["ok"]
    database: Literal["ok"] = Field(description="A query on the database succeeded.")
    schema_version: str = Field(description="The database's Alembic revision (the newest).")
    engine: Literal["ready", "starting"] = Field(
        description="Whether the learning engine (PyBullet scene, recorder) is built yet.")


@lru_cache(maxsize=1)
def _head_revision() -> str:
    from alembic.script import ScriptDirectory

    from server.core.migrations import alembic_config

    head = ScriptDirectory.from_config(alembic_config()).get_current_head()
    return str(head)


@router.get(
    "/health",
    response_model=HealthOut,
    responses={503: {"model": ErrorOut, "description": "The database does not answer or is "
                                                        "not at the newest migration"}},
    summary="Health check",
)
def health(request: Request) -> HealthOut | JSONResponse:
    """200 when the database answers and is at the newest migration; 503 otherwise."""
    try:
        with request.app.state.db_engine.connect() as conn:
            conn.execute(text("SELECT 1"))
            revision = conn.execute(text("SELECT version_num FROM alembic_version")).scalar()
    except Exception as exc:  # any database failure is "unhealthy", never a 500
        log.warning("health check: the database does not answer: %s", type(exc).__name__)
        return JSONResponse({"detail": "the database does not answer"}, status_code=503,
                            headers={"Cache-Control": "no-store"})
    if revision != _head_revision():
        return JSONResponse(
            {"detail": f"the database is at revision {revision}, not the newest; restart "
                       "`throwlab serve` to upgrade it"},
            status_code=503, headers={"Cache-Control": "no-store"})
    built = request.app.state.engine_built()
    return HealthOut(status="ok", database="ok", schema_version=str(revision),
                     engine="ready" if built else "starting")
