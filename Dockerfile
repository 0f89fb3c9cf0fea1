# GroundGazer server: docker compose up (see docker-compose.yml and docs/server.md).
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

WORKDIR /app
COPY pyproject.toml README.md ./
COPY groundgazer ./groundgazer
COPY labeler ./labeler
COPY server ./server
COPY static ./static
RUN apt-get update && apt-get install -y --no-install-recommends libturbojpeg0 \
    && rm -rf /var/lib/apt/lists/* \
    && pip install . \
    && useradd --create-home --uid 1000 groundgazer \
    && mkdir -p /data && chown groundgazer /data

# The installed package has everything (static/ ships inside it); /app is only the build input.
# Listening on 0.0.0.0 (the container's interface) needs an API token: docker run -e GG_API_TOKEN=...
# (docker-compose.yml passes it as a required variable).
ENV GG_HOST=0.0.0.0 \
    GG_DATA_DIR=/data \
    GG_PORT=8000 \
    GG_VISER_PORT=8081

USER groundgazer
VOLUME ["/data"]
EXPOSE 8000 8081

HEALTHCHECK --interval=30s --timeout=5s --start-period=30s --retries=3 \
    CMD python -c "import json, urllib.request; assert json.load(urllib.request.urlopen('http://127.0.0.1:8000/health', timeout=4))['status'] == 'ok'"

CMD ["groundgazer", "serve"]
