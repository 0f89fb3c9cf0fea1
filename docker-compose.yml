# docker compose up -d   ->  dashboard on http://127.0.0.1:8000/, 3D view on http://127.0.0.1:8081/
# The data directory (SQLite database, runs, kept frames, simulator cache) lives in the
# named volume "groundgazer-data".  Settings: GG_* variables, see docs/server.md.
services:
  groundgazer:
    build: .
    image: groundgazer:latest
    # the demo (a looping simulated drive); for a camera or recordings use e.g.
    #   command: ["groundgazer", "serve", "--source", "/recordings/drive.mp4", "--rig", "/config/rig.yaml", "--floor", "/config/floor.yaml"]
    command: ["groundgazer", "demo"]
    environment:
      GG_HOST: 0.0.0.0            # inside the container; the ports below stay on the host's loopback
      GG_DATA_DIR: /data
      GG_PORT: "8000"
      GG_VISER_PORT: "8081"
      # GG_API_TOKEN: change-me   # require "Authorization: Bearer change-me" for every state change
      # GG_ALLOWED_ROOTS: '["/recordings", "/config"]'
    volumes:
      - groundgazer-data:/data
      # - ./recordings:/recordings:ro
      # - ./config:/config:ro
    # devices:
    #   - /dev/video0:/dev/video0  # for --source camera:0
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
    stop_grace_period: 30s         # a clean stop writes every pending pose

volumes:
  groundgazer-data:
