# Every service on the host's network instead of compose's bridge (Linux; a Docker engine started with
# --bridge=none, as on the test machines): the services find each other on loopback under their
# compose names, and the SITL's GCS link reaches a ground station on this host directly.
#   docker-compose -f docker-compose.yml -f docker/host-network.yml up
x-host: &host
  network_mode: host
  extra_hosts:
    - "mosquitto:127.0.0.1"
    - "sitl:127.0.0.1"
    - "cas:127.0.0.1"
    - "ardupilot:127.0.0.1"
    - "host.docker.internal:127.0.0.1"

services:
  mosquitto:
    <<: *host
  sitl:
    <<: *host
  cas:
    <<: *host
  ardupilot:
    <<: *host
  cas-ardupilot:
    <<: *host
  emit-ardupilot:
    <<: *host
  mavproxy:
    <<: *host
