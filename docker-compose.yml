# GroundGazer with Docker Compose (docs/server.md, "Docker").
#
# The lab: the server on a PostgreSQL database, for several robots and annotators:
#   GG_DB_PASSWORD=... GG_API_TOKEN=... docker compose up -d
# The demo: one server on SQLite with a looping simulated drive, nothing else:
#   GG_DB_PASSWORD=unused GG_API_TOKEN=... docker compose up -d demo
# (Compose checks the required variables of the whole file, also of services it does not
# start.)  Either way: dashboard on http://127.0.0.1:8000/, 3D view on http://127.0.0.1:8081/.
#
# Secrets come from the environment (or an .env file beside this one), never from this file:
#   GG_DB_PASSWORD  the database password (PostgreSQL's superuser "groundgazer"); the server
#                   gets it as PGPASSWORD, so it needs no escaping in a URL
#   GG_API_TOKEN    every state-changing request needs "Authorization: Bearer <token>"
#
# Binding: the server refuses to listen beyond loopback without an API token.  In a container
# it must listen on 0.0.0.0 (the container's own network interface; Docker forwards the
# published port to it), so every service here gets GG_API_TOKEN as a required variable: the
# rule is met, never switched off.  The published ports stay on the host's loopback; to let
# other machines in, change "127.0.0.1:8000:8000" to "8000:8000" (the token already guards
# every write) and set GG_ALLOWED_ROOTS.

x-groundgazer: &groundgazer
  build: .
  image: groundgazer:latest
  ports:
    - "127.0.0.1:8000:8000"     # HTTP API + dashboard
    - "127.0.0.1:8081:8081"     # viser 3D view
  healthcheck:
    test: ["CMD", "python", "-c", "import json, urllib.request; assert json.load(urllib.request.urlopen('http://127.0.0.1:8000/health', timeout=4))['status'] == 'ok'"]
    interval: 30s
    timeout: 5s
    start_period: 30s
    retries: 3
  restart: unless-stopped
  stop_grace_period: 30s        # a clean stop writes every pending pose

services:
  postgres:
    image: postgres:17
    environment:
      POSTGRES_USER: groundgazer
      POSTGRES_DB: groundgazer
      POSTGRES_PASSWORD: ${GG_DB_PASSWORD:?set GG_DB_PASSWORD, the lab database password}
    volumes:
      - groundgazer-postgres:/var/lib/postgresql/data
    # ports:
    #   - "127.0.0.1:5432:5432"  # for the lab's scripts on this host
    healthcheck:
      test: ["CMD", "pg_isready", "--username=groundgazer", "--dbname=groundgazer"]
      interval: 5s
      timeout: 5s
      start_period: 30s
      retries: 12
    restart: unless-stopped

  groundgazer:
    <<: *groundgazer
    # runs start through the API (camera, push, recordings); for a camera add
    #   devices: ["/dev/video0:/dev/video0"]
    command: ["groundgazer", "serve"]
    depends_on:
      postgres:
        condition: service_healthy   # the server migrates the schema at start
    environment:
      GG_HOST: 0.0.0.0               # inside the container; see "Binding" above
      GG_PORT: "8000"
      GG_VISER_PORT: "8081"
      GG_DATA_DIR: /data             # rig, floor and kept frames of the runs
      GG_DATABASE_URL: postgresql+psycopg://groundgazer@postgres:5432/groundgazer
      PGPASSWORD: ${GG_DB_PASSWORD:?set GG_DB_PASSWORD, the lab database password}
      GG_API_TOKEN: ${GG_API_TOKEN:?set GG_API_TOKEN, the token for every state change}
      # GG_ALLOWED_ROOTS: '["/recordings", "/config"]'
    volumes:
      - groundgazer-data:/data
      # - ./recordings:/recordings:ro
      # - ./config:/config:ro

  demo:
    <<: *groundgazer
    profiles: [demo]
    command: ["groundgazer", "demo"]
    environment:
      GG_HOST: 0.0.0.0               # inside the container; see "Binding" above
      GG_PORT: "8000"
      GG_VISER_PORT: "8081"
      GG_DATA_DIR: /data             # SQLite database, runs, simulator cache
      GG_API_TOKEN: ${GG_API_TOKEN:?set GG_API_TOKEN, the token for every state change}
    volumes:
      - groundgazer-demo-data:/data

volumes:
  groundgazer-postgres:
  groundgazer-data:
  groundgazer-demo-data:
