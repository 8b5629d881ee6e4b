"""Server settings, read from ``THROWLAB_*`` environment variables (pydantic-settings).

| variable | default | meaning |
| --- | --- | --- |
| ``THROWLAB_DATA_DIR`` | ``./data`` (relative to the working directory) | recordings, SQLite |
| ``THROWLAB_DATABASE_URL`` | ``sqlite:///<DATA_DIR>/throwlab.sqlite3`` | any SQLAlchemy URL |
| ``THROWLAB_HOST`` | ``127.0.0.1`` | interface ``throwlab serve`` listens on |
| ``THROWLAB_PORT`` | ``8000`` | port ``throwlab serve`` listens on |
| ``THROWLAB_ADMIN_TOKEN`` | unset | the experimenter token (dashboard) |
| ``THROWLAB_MAX_BODY_BYTES`` | ``65536`` | largest accepted request body |
| ``THROWLAB_SQLITE_SYNCHRONOUS`` | ``FULL`` | ``NORMAL``: faster commits, still safe |
|  |  | against a killed server, not a power cut |
| ``THROWLAB_MAX_UPLOAD_BYTES`` | ``524288`` | largest configuration upload (experimenter) |
| ``THROWLAB_THREADS`` | ``8`` | worker threads per process for the (synchronous) requests |
| ``THROWLAB_TEST_PAUSE_DIR`` | unset | TESTS ONLY: arms the pause points of |
|  |  | :mod:`server.core.faults` (the kill-mid-rating test); never set it in a study |
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import Literal

from pydantic import Field, SecretStr, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict


class Settings(BaseSettings):
    """Configuration of one ThrowLab server process."""

    model_config = SettingsConfigDict(env_prefix="THROWLAB_", extra="ignore")

    data_dir: Path = Field(default=Path("./data"), description="Recordings and the SQLite file.")
    database_url: str = Field(
        default="", description="SQLAlchemy URL; empty means SQLite in the data directory."
    )
    host: str = "127.0.0.1"
    port: int = Field(default=8000, ge=0, le=65535)
    admin_token: SecretStr | None = None
    max_body_bytes: int = Field(default=64 * 1024, ge=1024)
    sqlite_synchronous: Literal["FULL", "NORMAL"] = Field(
        default="FULL",
        description="SQLite's synchronous mode (WAL): FULL survives a power cut, NORMAL (one "
        "fsync less per commit) survives a killed process but may lose the last commits "
        "to a power cut.",
    )
    max_upload_bytes: int = Field(default=512 * 1024, ge=1024)
    threads: int = Field(
        default=8, ge=1, le=256,
        description="Threads per process running requests (anyio's default is 40). Requests "
        "beyond it queue in arrival order; fewer threads fighting over the GIL hold the engine "
        "and database locks for less time (p95 under load 2-3 times lower than with 40).",
    )
    test_pause_dir: Path | None = Field(
        default=None,
        description="Tests only (the durability test): a directory whose files arm the pause "
        "points of server.core.faults, where a request waits to be killed. Unset (the default) "
        "the points do nothing.",
    )

    @model_validator(mode="after")
    def _defaults(self) -> Settings:
        self.data_dir = self.data_dir.expanduser().resolve()
        if not self.database_url:
            self.database_url = f"sqlite:///{self.data_dir / 'throwlab.sqlite3'}"
        return self

    @property
    def recordings_dir(self) -> Path:
        """Where the ``.viser`` recording of every throw is kept."""
        return self.data_dir / "recordings"

    def ensure_dirs(self) -> None:
        """Create the data and recordings directories if missing."""
        self.recordings_dir.mkdir(parents=True, exist_ok=True)


@lru_cache(maxsize=1)
def get_settings() -> Settings:
    """The process's settings, read once from the environment."""
    return Settings()
