# One image for the project: the SITL, the daemon and the tools (docker-compose.yml runs it).
# scripts/docker-build makes the wheels on the host first (pip wheel), so the build itself needs no
# package registry; BASE defaults to the official Python image and takes any Debian-like image with
# python3 and venv (the tests build one from Debian packages).
ARG BASE=python:3.11-slim
FROM ${BASE}
ARG EXTRAS=""
COPY build/wheels/ /tmp/wheels/
RUN python3 -m venv /opt/uamcas \
 && /opt/uamcas/bin/pip install --no-cache-dir --no-index --find-links /tmp/wheels "uamcas-mav${EXTRAS}" \
 && rm -rf /tmp/wheels \
 && useradd --create-home --uid 1000 uamcas \
 && mkdir -p /logs && chown uamcas /logs
COPY scenarios/ /home/uamcas/scenarios/
ENV PATH=/opt/uamcas/bin:$PATH PYTHONUNBUFFERED=1
USER uamcas
WORKDIR /home/uamcas
VOLUME /logs
# the ground station's port: the SITL's GCS link (docs/gcs.md)
EXPOSE 14550/udp
CMD ["uamcas", "--help"]
