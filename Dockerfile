# ThrowLab study server: `throwlab serve`, the SQLite file on a volume (/data).
#
#   docker build -t throwlab .
#   docker run -d --name throwlab -p 8000:8000 -v throwlab-data:/data \
#       -e THROWLAB_ADMIN_TOKEN="$(python3 -c 'import secrets; print(secrets.token_urlsafe(32))')" \
#       throwlab
#
# Against PostgreSQL instead of SQLite: add -e THROWLAB_DATABASE_URL=postgresql+psycopg://USER:PASSWORD@HOST:5432/DB
# (the driver is installed below; recordings still go to /data). Several workers: append
# `throwlab serve --host 0.0.0.0 --workers 2` to `docker run`. See docs/deployment.md, "Docker".

# Python 3.13, the newest ThrowLab supports. PyPI's pybullet has wheels for 3.11 only, so a
# builder stage compiles it (g++, 7-10 min); the runtime stage installs that wheel and has no
# compiler. (Needs BuildKit, Docker's default builder since 23.0, for the RUN --mount below.)
FROM python:3.13-slim AS builder
RUN apt-get update \
    && apt-get install -y --no-install-recommends g++ \
    && rm -rf /var/lib/apt/lists/*
COPY pyproject.toml /src/pyproject.toml
# pybullet as pyproject.toml requires it, compiled into a wheel
RUN pip wheel --no-cache-dir --no-deps --wheel-dir /wheels "$(python3 -c 'import tomllib; \
        print(next(d for d in tomllib.load(open("/src/pyproject.toml", "rb"))["project"]["dependencies"] \
                   if d.startswith("pybullet")))')"

FROM python:3.13-slim

# System libraries: none beyond the slim base. Every compiled dependency is a manylinux wheel
# (numpy, scipy, matplotlib, uvloop, psycopg[binary] with its own libpq) or the builder's
# pybullet wheel, and needs only libc, libm, libstdc++, libgcc_s and zlib, which the base image
# has; tests/test_dockerfile.py checks every installed extension module for any other library.
ENV PYTHONUNBUFFERED=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1
# While the image builds (ARG: not kept in the image), pip takes the builder's wheels first.
ARG PIP_FIND_LINKS=/wheels

# A non-root user owns the code, the environment and the data volume.
RUN useradd --create-home --uid 10001 --shell /usr/sbin/nologin throwlab \
    && mkdir /data \
    && chown throwlab:throwlab /data
WORKDIR /app
COPY --chown=throwlab:throwlab . /app
USER throwlab

# The README's set-up, word for word (first command, up to `throwlab serve`), then the README's
# PostgreSQL driver line; the builder's wheels are mounted for them only (not copied into a layer).
RUN --mount=type=bind,from=builder,source=/wheels,target=/wheels \
    python3 -m venv .venv && .venv/bin/pip install -e .
RUN --mount=type=bind,from=builder,source=/wheels,target=/wheels \
    .venv/bin/pip install -e '.[postgres]'

ENV PATH=/app/.venv/bin:$PATH \
    THROWLAB_DATA_DIR=/data \
    THROWLAB_PORT=8000
VOLUME ["/data"]
EXPOSE 8000

# GET /api/health: 200 when the database answers and is at the newest migration.
HEALTHCHECK --interval=30s --timeout=5s --start-period=60s --retries=3 \
    CMD ["python", "-c", "import os, urllib.request as u; u.urlopen('http://127.0.0.1:%s/api/health' % os.environ.get('THROWLAB_PORT', '8000'), timeout=4)"]

CMD ["throwlab", "serve", "--host", "0.0.0.0"]
