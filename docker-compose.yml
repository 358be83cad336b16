# The stack in containers: a broker, the built-in SITL flying a scenario, and the CAS daemon against
# both (docs/docker.md). Build first: scripts/docker-build. Then: docker-compose up.
# Chosen by environment variables: UAMCAS_SCENARIO, UAMCAS_CONFIG, UAMCAS_SPEEDUP, UAMCAS_DEPART_AT.
# QGroundControl on the host gets the vehicle on UDP 14550 with no settings: the SITL sends there
# (so 14550 is not published: a published 14550 would take the port from QGC). The broker's 1883 is
# published by docker-compose.override.yml, which `docker-compose up` reads by itself; the
# host-network variant (docker/host-network.yml) leaves it out, as host networking must.
# Profiles: `ardupilot` (ArduCopter SITL from UAMCAS_ARDUPILOT_DIR, with its own daemon and the
# intruders' emitter), `mavproxy` (MAVProxy with the CAS module, between the SITL and the host's GCS).

x-uamcas: &uamcas
  image: uamcas-mav:${UAMCAS_TAG:-latest}
  build:
    context: .
    args:
      BASE: ${UAMCAS_BASE:-python:3.11-slim}
  volumes:
    - uamcas-logs:/logs
  extra_hosts:
    - "host.docker.internal:host-gateway"
  init: true

services:
  mosquitto:
    image: ${UAMCAS_MOSQUITTO_IMAGE:-eclipse-mosquitto:2}
    command: ["mosquitto", "-c", "/mosquitto/config/mosquitto.conf"]
    volumes:
      - ./docker/mosquitto.conf:/mosquitto/config/mosquitto.conf:ro
      - mosquitto-data:/mosquitto/data
    healthcheck:
      test: ["CMD", "mosquitto_sub", "-h", "127.0.0.1", "-p", "${UAMCAS_MQTT_PORT:-1883}", "-t", "$$SYS/broker/version", "-C", "1", "-W", "3"]
      interval: 5s
      timeout: 5s
      retries: 5

  sitl:
    <<: *uamcas
    command: ["uamcas", "sitl",
              "--scenario", "${UAMCAS_SCENARIO:-scenarios/airborne/05_drone_headon_predictable.toml}",
              "--config", "${UAMCAS_CONFIG:-multicopter}", "--speedup", "${UAMCAS_SPEEDUP:-1}",
              "--cas", "udpout:cas:${UAMCAS_CAS_PORT:-14541}",
              "--gcs", "udpout:${UAMCAS_GCS_HOST:-host.docker.internal}:${UAMCAS_GCS_PORT:-14550}",
              "--no-link", "api", "--duration", "86400", "--status-file", "/logs/sitl-status.json"]
    healthcheck:
      test: ["CMD", "uamcas", "health", "/logs/sitl-status.json", "--max-age", "5"]
      interval: 5s
      timeout: 5s
      retries: 3

  cas:
    <<: *uamcas
    command: ["uamcas", "daemon", "--master", "udpin:0.0.0.0:${UAMCAS_CAS_PORT:-14541}",
              "--config", "${UAMCAS_CONFIG:-multicopter}", "--depart-at", "${UAMCAS_DEPART_AT:-10}",
              "--mqtt", "mqtt://mosquitto:${UAMCAS_MQTT_PORT:-1883}", "--log-dir", "/logs/cas",
              "--status-file", "/logs/cas-status.json"]
    depends_on:
      mosquitto:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "uamcas", "health", "/logs/cas-status.json", "--max-age", "5", "--require-link"]
      interval: 5s
      timeout: 5s
      retries: 3

  ardupilot:
    <<: *uamcas
    profiles: ["ardupilot"]
    volumes:
      - ${UAMCAS_ARDUPILOT_DIR:-../shared/ardupilot}:/ardupilot:ro
      - ./docker/arducopter-uamcas.parm:/etc/uamcas/arducopter-uamcas.parm:ro
      - uamcas-logs:/logs
    working_dir: /logs
    command: ["/ardupilot/bin/arducopter", "--model", "+", "--speedup", "${UAMCAS_SPEEDUP:-1}", "-I", "0", "-w",
              "--defaults", "/ardupilot/params/copter.parm,/etc/uamcas/arducopter-uamcas.parm",
              "--home=48.35398,11.78156,448,0",
              "--serial0", "tcp:0"]
    healthcheck:
      test: ["CMD", "python3", "-c", "import socket; socket.create_connection(('127.0.0.1', 5763), 2).close()"]
      interval: 5s
      timeout: 5s
      retries: 5

  cas-ardupilot:
    <<: *uamcas
    profiles: ["ardupilot"]
    command: ["uamcas", "daemon", "--master", "tcp:ardupilot:5763", "--config", "${UAMCAS_CONFIG:-multicopter}",
              "--depart-at", "${UAMCAS_DEPART_AT:-10}", "--log-dir", "/logs/cas-ardupilot",
              "--status-file", "/logs/cas-ardupilot-status.json"]
    depends_on:
      ardupilot:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "uamcas", "health", "/logs/cas-ardupilot-status.json", "--max-age", "5", "--require-link"]
      interval: 5s
      timeout: 5s
      retries: 3

  emit-ardupilot:
    <<: *uamcas
    profiles: ["ardupilot"]
    command: ["uamcas", "emit", "${UAMCAS_SCENARIO:-scenarios/airborne/05_drone_headon_predictable.toml}",
              "--to", "tcp:ardupilot:5762", "--ownship", "tcp:ardupilot:5762",
              "--config", "${UAMCAS_CONFIG:-multicopter}", "--until-landed"]
    depends_on:
      ardupilot:
        condition: service_healthy

  mavproxy:
    <<: *uamcas
    profiles: ["mavproxy"]
    image: uamcas-mav-gcs:${UAMCAS_TAG:-latest}
    build:
      context: .
      args:
        BASE: ${UAMCAS_BASE:-python:3.11-slim}
        EXTRAS: "[gcs]"
    stdin_open: true
    tty: true
    command: ["mavproxy.py", "--master", "udpin:0.0.0.0:${UAMCAS_GCS_PORT:-14550}",
              "--out", "udpout:host.docker.internal:14550",
              "--load-module", "uamcas_mav.integrations.mavproxy,adsb", "--state-basedir", "/logs/mavproxy",
              "--logfile", "/logs/mavproxy/mav.tlog"]

volumes:
  uamcas-logs:
  mosquitto-data:
