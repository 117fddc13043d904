# cspr backend image: the operator console built in a Node stage, then the C core built as the CPython extension
# and the cspr command. One image runs every cspr service (core, api + console, viz, router, tools).

# --- the operator console (frontend/: TypeScript + React + Vite) -> /console/dist --------------------------------
FROM node:20.20.2-bookworm-slim AS console
WORKDIR /console
COPY frontend/package.json frontend/package-lock.json ./
RUN npm ci --no-audit --no-fund
COPY frontend/index.html frontend/vite.config.ts frontend/tsconfig.json ./
COPY frontend/src ./src
RUN npm run build

# --- the backend (postgresql-client: pg_dump/pg_restore of the backups, Debian 12's 15 like the server) ------------------------------------------------------------------------------------------------
FROM python:3.11-slim-bookworm
RUN apt-get update && apt-get install -y --no-install-recommends gcc make postgresql-client && rm -rf /var/lib/apt/lists/*
WORKDIR /opt/cspr
COPY requirements.txt requirements-dev.txt pyproject.toml setup.py README.md ./
COPY backend ./backend
COPY shared ./shared
RUN pip install --no-cache-dir -r requirements.txt "setuptools==80.9.0" "wheel==0.45.1" \
 && pip install --no-cache-dir --no-build-isolation --no-deps .
COPY --from=console /console/dist ./frontend/dist
# The console is served by `cspr api` at / from CSPR_API_CONSOLE_DIR (an installed package cannot find the
# repository's frontend/dist by itself).
ENV CSPR_ROBOTS_DIR=/opt/cspr/shared/robots \
    CSPR_SCHEMAS_DIR=/opt/cspr/shared/schemas \
    CSPR_API_CONSOLE_DIR=/opt/cspr/frontend/dist
ENTRYPOINT ["cspr"]
CMD ["--help"]
