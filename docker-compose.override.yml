# Read by `docker-compose up` on its own (not with -f): the broker reachable from the host, for an
# operations centre's subscriber (docs/mqtt.md). Kept apart so that docker/host-network.yml, which
# cannot publish ports, can be used instead of it.
services:
  mosquitto:
    ports:
      - "${UAMCAS_MQTT_PUBLISH:-1883}:1883"
