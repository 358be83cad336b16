# The stack with the broker of docker/mosquitto-secure.conf: no anonymous clients, a password file,
# the ACL that keeps each vehicle under its own prefix, TLS on 8883 (docs/docker.md, "Secure broker").
#   scripts/mqtt-credentials build/mqtt mosquitto sys1:"$(openssl rand -hex 16)" ops:"$(openssl rand -hex 16)"
#   printf %s "<sys1's password>" > build/mqtt/sys1.password && chmod 600 build/mqtt/sys1.password
#   docker-compose -f docker-compose.yml -f docker/secure.yml up
# The credentials' folder: UAMCAS_MQTT_CREDENTIALS (default build/mqtt). The operations centre connects
# to mqtts://ops@HOST:8883 with build/mqtt/ca.crt; 1883 is not published (nor listened on).
services:
  mosquitto:
    volumes:
      - ./docker/mosquitto-secure.conf:/mosquitto/config/mosquitto.conf:ro
      - ./docker/mosquitto.acl:/mosquitto/config/acl:ro
      - ${UAMCAS_MQTT_CREDENTIALS:-./build/mqtt}/passwd:/mosquitto/config/passwd:ro
      - ${UAMCAS_MQTT_CREDENTIALS:-./build/mqtt}:/mosquitto/certs:ro
    ports:
      - "${UAMCAS_MQTTS_PORT:-8883}:8883"
    healthcheck:
      # up, speaking MQTT over TLS with a certificate the CA vouches for, and refusing who has no password
      test: ["CMD-SHELL", "mosquitto_sub -h localhost -p 8883 --cafile /mosquitto/certs/ca.crt -t health -C 1 -W 3 2>&1 | grep -q 'not authori'"]

  cas:
    volumes:
      - uamcas-logs:/logs
      - ${UAMCAS_MQTT_CREDENTIALS:-./build/mqtt}/ca.crt:/run/uamcas/ca.crt:ro
      - ${UAMCAS_MQTT_CREDENTIALS:-./build/mqtt}/sys1.password:/run/uamcas/sys1.password:ro
    command: ["uamcas", "daemon", "--master", "udpin:0.0.0.0:${UAMCAS_CAS_PORT:-14541}",
              "--config", "${UAMCAS_CONFIG:-multicopter}", "--depart-at", "${UAMCAS_DEPART_AT:-10}",
              "--mqtt", "mqtts://sys1@mosquitto:8883", "--mqtt-ca", "/run/uamcas/ca.crt",
              "--mqtt-password-file", "/run/uamcas/sys1.password", "--vehicle-id", "sys1",
              "--log-dir", "/logs/cas", "--status-file", "/logs/cas-status.json"]
