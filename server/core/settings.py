"""Server settings, read from ``THROWLAB_*`` environment variables (pydantic-settings).

| variable | default | meaning |
| --- | --- | --- |
| ``THROWLAB_DATA_DIR`` | ``./data`` (relative to the working directory) | recordings, SQLite |
| ``THROWLAB_DATABASE_URL`` | ``sqlite:///<DATA_DIR>/throwlab.sqlite3`` | any SQLAlchemy URL |
| ``THROWLAB_HOST`` | ``127.0.0.1`` | interface ``throwlab serve`` listens on |
| ``THROWLAB_PORT`` | ``8000`` | port ``throwlab serve`` listens on |
| ``THROWLAB_ADMIN_TOKEN`` | unset | the experimenter token (dashboard) |
| ``THROWLAB_ROBOT_TOKEN`` | unset | the robot bridge's token (``/api/robot``); unset: no bridge |
| ``THROWLAB_MAX_BODY_BYTES`` | ``65536`` | largest accepted request body |
| ``THROWLAB_SQLITE_SYNCHRONOUS`` | ``FULL`` | ``NORMAL``: faster commits, still safe |
|  |  | against a killed server, not a power cut |
| ``THROWLAB_MAX_UPLOAD_BYTES`` | ``524288`` | largest configuration upload (experimenter) |
| ``THROWLAB_THREADS`` | ``8`` | worker threads per process for the (synchronous) requests |
| ``THROWLAB_TRUSTED_PROXIES`` | ``127.0.0.1`` | reverse proxies whose ``X-Forwarded-For`` and |
|  |  | ``X-Forwarded-Proto`` are believed (comma-separated addresses or networks; empty: none) |
| ``THROWLAB_RATE_LIMITS`` | ``true`` | ``false``: every rate limit off (the load benchmark) |
| ``THROWLAB_ENROL_LIMIT_PER_ADDRESS`` | ``200/hour`` | enrolments from one client address |
| ``THROWLAB_ENROL_LIMIT_PER_STUDY`` | ``1000/hour`` | enrolments into one study, from anywhere |
| ``THROWLAB_TOKEN_FAILURES_FREE`` | ``5`` | wrong experimenter tokens per address before a delay |
| ``THROWLAB_TOKEN_FAILURE_DELAY_S`` | ``1`` | the first delay; it doubles with every further |
|  |  | wrong token, up to ``THROWLAB_TOKEN_FAILURE_MAX_DELAY_S`` (``300``) |
| ``THROWLAB_RATE_LIMIT_STORAGE`` | ``memory`` | ``database``: the limits counted in the database, |
|  |  | shared by every worker and host (docs/deployment-several-hosts.md) |
| ``THROWLAB_RECORDINGS_STORE`` | ``folder`` | ``database``: the throws' recordings kept in the |
|  |  | database, which every host reads, instead of ``<DATA_DIR>/recordings`` |
| ``THROWLAB_TEST_PAUSE_DIR`` | unset | TESTS ONLY: arms the pause points of |
|  |  | :mod:`server.core.faults` (the kill-mid-rating test); never set it in a study |

By default the rate limits are counted in each worker process's memory: see the README's
security section, and ``THROWLAB_RATE_LIMIT_STORAGE`` for several hosts.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import Literal

from pydantic import Field, SecretStr, field_validator, model_validator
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
    robot_token: SecretStr | None = Field(
        default=None, description="The robot bridge's token (only /api/robot/ takes it); at "
        "least 16 characters and not the experimenter token.")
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

    trusted_proxies: str = Field(
        default="127.0.0.1",
        description="Addresses or networks (comma-separated) of the reverse proxies whose "
        "X-Forwarded-For (the client address) and X-Forwarded-Proto (https) headers are "
        "believed; from anyone else those headers are ignored. Empty: trust no one.",
    )
    rate_limits: bool = Field(
        default=True, description="False switches every rate limit off (the load benchmark)."
    )
    enrol_limit_per_address: str = Field(
        default="200/hour",
        description="Enrolments from one client address (a `limits` rate: COUNT/PERIOD, e.g. "
        "'200/hour', '20 per minute'). Generous: a lab room or a campus network may reach us "
        "from one address, and 200 in an hour is several rooms' worth.",
    )
    enrol_limit_per_study: str = Field(
        default="1000/hour",
        description="Enrolments into one study from all addresses together: bounds how fast a "
        "script with many addresses can fill a study and skew its counterbalancing, while a "
        "crowd-sourcing launch (hundreds of people within minutes) stays below it.",
    )
    rate_limit_storage: Literal["memory", "database"] = Field(
        default="memory",
        description="Where the rate limits are counted: 'memory' (each worker process on its "
        "own) or 'database' (every worker and host behind the database together).",
    )
    recordings_store: Literal["folder", "database"] = Field(
        default="folder",
        description="Where the throws' recordings are kept: 'folder' (DATA_DIR/recordings) or "
        "'database' (every host behind the database serves every recording).",
    )
    token_failures_free: int = Field(
        default=5, ge=0,
        description="Distinct wrong experimenter tokens one client address may send before "
        "it has to wait.",
    )
    token_failure_delay_s: float = Field(
        default=1.0, gt=0, description="The wait after the first wrong token beyond the free "
        "ones; it doubles with each further distinct wrong token.",
    )
    token_failure_max_delay_s: float = Field(
        default=300.0, gt=0, description="The longest wait between two token guesses.",
    )

    @field_validator("enrol_limit_per_address", "enrol_limit_per_study")
    @classmethod
    def _a_rate(cls, value: str) -> str:
        from limits import parse

        try:
            parse(value)
        except ValueError:
            raise ValueError(
                f"{value!r} is not a rate such as '200/hour' or '20 per minute'") from None
        return value

    @model_validator(mode="after")
    def _defaults(self) -> Settings:
        if self.robot_token is not None:
            robot = self.robot_token.get_secret_value()
            if len(robot) < 16:
                raise ValueError("THROWLAB_ROBOT_TOKEN must have at least 16 characters")
            if self.admin_token is not None and robot == self.admin_token.get_secret_value():
                raise ValueError("THROWLAB_ROBOT_TOKEN must differ from THROWLAB_ADMIN_TOKEN")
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
