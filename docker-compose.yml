# cspr plant install: PostgreSQL, a Zenoh router, the control service of one robot, two job-service instances
# sharing the database (one dispatches under the dispatch lease, both serve the API and the operator console at /,
# built into the image by deploy/Dockerfile's Node stage) and the live 3D view. See deploy/README.md.
#
#   echo "CSPR_DB_PASSWORD=$(openssl rand -hex 16)" > .env
#   docker compose up -d
#   docker compose run --rm cspr-token            # prints an operator token once
#   curl -H "Authorization: Bearer $TOKEN" http://127.0.0.1:8000/api/v1/robots
#
# Host ports are published on 127.0.0.1 only; inside the compose network the services listen on all interfaces
# of their container. Put a TLS-terminating reverse proxy in front of the API before exposing it further.
name: cspr

x-cspr-image: &cspr-image
  image: cspr/backend:0.1.0
  build:
    context: .
    dockerfile: deploy/Dockerfile

x-cspr-api: &cspr-api
  <<: *cspr-image
  environment: &cspr-api-env
    CSPR_DATABASE_URL: postgresql+psycopg://cspr:${CSPR_DB_PASSWORD:?set CSPR_DB_PASSWORD in .env}@postgres:5432/cspr
    CSPR_API_ZENOH_CONNECT: tcp/zenoh:7447
    CSPR_API_ROBOTS: cogiro-1
    CSPR_API_ROBOT_MODEL: cogiro
    CSPR_API_CONSOLE_ORIGIN: ${CSPR_API_CONSOLE_ORIGIN:-http://127.0.0.1:5173}
    CSPR_API_DISPATCH_LEASE_S: "10"
    CSPR_LOG_LEVEL: INFO
  depends_on:
    postgres:
      condition: service_healthy
    zenoh:
      condition: service_started
  healthcheck:
    test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/health', timeout=2)"]
    interval: 10s
    timeout: 3s
    retries: 5
  restart: unless-stopped

services:
  postgres:
    image: postgres:15.18-bookworm
    environment:
      POSTGRES_USER: cspr
      POSTGRES_DB: cspr
      POSTGRES_PASSWORD: ${CSPR_DB_PASSWORD:?set CSPR_DB_PASSWORD in .env}
    volumes:
      - cspr-pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "cspr", "-d", "cspr"]
      interval: 5s
      timeout: 3s
      retries: 12
    restart: unless-stopped

  zenoh:
    image: eclipse/zenoh:1.10.2
    command: ["-c", "/etc/zenoh/zenohd.json5"]
    volumes:
      - ./deploy/zenohd.json5:/etc/zenoh/zenohd.json5:ro
    ports:
      - "127.0.0.1:7447:7447"
    restart: unless-stopped

  # The simulated CoGiRo. For a real robot, the CAN bridge replaces the simulated plant. The loop asks for
  # SCHED_FIFO; without CAP_SYS_NICE it runs with normal scheduling and says so in its log.
  cspr-core:
    <<: *cspr-image
    command: ["core", "--robot", "cogiro", "--robot-id", "cogiro-1", "--mode", "client", "--connect", "tcp/zenoh:7447",
              "--fifo-priority", "80", "--mlock"]
    environment:
      CSPR_DATA_DIR: /var/lib/cspr  # its motion file: a restart reports the motion it lost (docs/operations.md)
      CSPR_CORE_ON_LINK_LOSS: finish  # or stop: pause the motion on its path when the router is gone for 2 s
    volumes:
      - cspr-core-data:/var/lib/cspr
    cap_add:
      - SYS_NICE
      - IPC_LOCK
    ulimits:
      rtprio: 99
      memlock: -1
    depends_on:
      - zenoh
    restart: unless-stopped

  cspr-api:
    <<: *cspr-api
    command: ["api", "--host", "0.0.0.0", "--port", "8000"]
    ports:
      - "127.0.0.1:8000:8000"

  cspr-api-2:
    <<: *cspr-api
    command: ["api", "--host", "0.0.0.0", "--port", "8000"]
    ports:
      - "127.0.0.1:8001:8000"

  # The live 3D view (viser, read-only): http://127.0.0.1:8080/. It links to the console of cspr-api.
  cspr-viz:
    <<: *cspr-image
    command: ["viz", "--host", "0.0.0.0", "--port", "8080", "--mode", "client", "--connect", "tcp/zenoh:7447"]
    environment:
      CSPR_VIZ_ROBOT_IDS: cogiro-1
      CSPR_VIZ_ROBOT_MODEL: cogiro
      CSPR_VIZ_CONSOLE_URL: http://127.0.0.1:8000/
      CSPR_LOG_LEVEL: INFO
    ports:
      - "127.0.0.1:8080:8080"
    depends_on:
      - zenoh
      - cspr-api
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8080/', timeout=2)"]
      interval: 10s
      timeout: 3s
      retries: 5
    restart: unless-stopped

  # One-shot tools: `docker compose run --rm cspr-token`, `docker compose run --rm cspr-td-check`,
  # `docker compose run --rm cspr-backup` (a dump of the job database into the
  # volume cspr-backups; copy it off the host: docs/operations.md).
  cspr-token:
    <<: *cspr-image
    profiles: ["tools"]
    command: ["token", "create", "--role", "operator", "--name", "compose"]
    environment:
      CSPR_DATABASE_URL: postgresql+psycopg://cspr:${CSPR_DB_PASSWORD:?set CSPR_DB_PASSWORD in .env}@postgres:5432/cspr
    depends_on:
      postgres:
        condition: service_healthy
    restart: "no"

  cspr-backup:
    <<: *cspr-image
    profiles: ["tools"]
    entrypoint: ["python", "-m", "cspr.ops.backup"]
    command: ["dump", "--dir", "/backups", "--keep", "14"]
    environment:
      CSPR_DATABASE_URL: postgresql+psycopg://cspr:${CSPR_DB_PASSWORD:?set CSPR_DB_PASSWORD in .env}@postgres:5432/cspr
    volumes:
      - cspr-backups:/backups
    depends_on:
      postgres:
        condition: service_healthy
    restart: "no"

  cspr-td-check:
    <<: *cspr-image
    profiles: ["tools"]
    command: ["td", "--robot", "cogiro", "--pose", "0", "0", "2", "0", "0", "0"]
    environment:
      CSPR_LOG_LEVEL: INFO
    restart: "no"

volumes:
  cspr-pgdata:
  cspr-core-data:
  cspr-backups:
