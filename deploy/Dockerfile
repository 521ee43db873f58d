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

# 2. The project alone (its dependencies are there: --no-deps; setuptools from the lock:
# --no-build-isolation, no download). Only what the package build needs (pyproject's readme
# included), so the image does not depend on what else lies in the checkout. The source tree
# goes once installed: nothing in the working directory shadows the package.
WORKDIR /src
COPY pyproject.toml README.md ./
COPY core ./core
COPY api ./api
COPY worker ./worker
RUN pip install --no-deps --no-build-isolation . && cd / && rm -rf /src

WORKDIR /home/crdesign
# Numeric, so that Kubernetes' runAsNonRoot can verify it.
USER 10001:10001

# numba's kernels compiled once, into the image (as the service user, who may add to the cache):
# otherwise every new container, each scaled-out worker too, compiles them before its first
# job, for minutes on a busy machine. A host with another CPU compiles its own on first use.
RUN python -c "from core.problem.builtins import builtin; from core.run import warm_up; \
builtin('mobile_platform'); warm_up()"

EXPOSE 8000 5555
CMD ["crdesign", "serve", "--host", "0.0.0.0", "--port", "8000"]
