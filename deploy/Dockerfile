# crdesign image: the API, the Celery workers and Flower all run from it (docker-compose.yml,
# deploy/k8s/). Build from the repository root:
#   docker build -f deploy/Dockerfile -t crdesign:0.1.0 .
# BASE_IMAGE: any Debian-like image with Python 3.11+ first on PATH and useradd; the official
# one unless a machine without Docker Hub passes a local stand-in (deploy/standin/).
ARG BASE_IMAGE=python:3.11-slim
FROM ${BASE_IMAGE}

# NUMBA_CACHE_DIR: the service user cannot write the cache of numba's cache=True kernels next
# to the installed package (owned by root), so it goes to a writable place.
ENV PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    NUMBA_CACHE_DIR=/tmp/numba-cache

RUN useradd --create-home --uid 10001 --user-group crdesign

# 1. The dependencies, every one pinned by the lock (./dev lock writes it from pyproject.toml
# and deploy/requirements.in): this layer is rebuilt only when the lock changes, so a change
# to the code reuses it and the rebuild takes seconds, and every build installs the same
# versions. The cad extra (build123d) serves STEP exports: GET /v1/jobs/{id}/export?format=step
COPY deploy/requirements.lock /tmp/requirements.lock
RUN pip install --no-deps -r /tmp/requirements.lock && pip check && rm /tmp/requirements.lock

# 2. The engine, core/, and numba's kernels compiled from it into the image (as the service
# user, who may add to the cache): otherwise every new container, each scaled-out worker too,
# compiles them before its first job, for minutes on a busy machine (a host with another CPU
# compiles its own on first use). numba keeps a compiled kernel while its source file's time
# and size are unchanged, so the code stays where COPY puts it (no install copies it again)
# and this layer is reused by a change to api/ or worker/; a change to core/ compiles anew.
WORKDIR /opt/crdesign
COPY core ./core
RUN python -m compileall -q core
USER 10001:10001
RUN PYTHONPATH=/opt/crdesign python -c "from core.problem.builtins import builtin; \
from core.run import warm_up; builtin('mobile_platform'); warm_up()"

# 3. The service and the project's install (seconds): an editable install puts /opt/crdesign's
# packages on the path and the crdesign command on PATH, with no dependency (--no-deps: all
# from the lock) and no download (--no-build-isolation: setuptools from the lock).
USER root
COPY pyproject.toml README.md ./
COPY api ./api
COPY worker ./worker
RUN pip install --no-deps --no-build-isolation -e . && python -m compileall -q api worker

WORKDIR /home/crdesign
# Numeric, so that Kubernetes' runAsNonRoot can verify it.
USER 10001:10001

EXPOSE 8000 5555
CMD ["crdesign", "serve", "--host", "0.0.0.0", "--port", "8000"]
