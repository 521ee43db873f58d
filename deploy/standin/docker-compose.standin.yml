# The compose stack on local stand-in images, for a machine that cannot pull from Docker Hub
# (the images come from deploy/standin/build-images.sh; the shipped file keeps the official
# ones). From the repository root:
#   read -r base redis < <(deploy/standin/build-images.sh)
#   export CRDESIGN_BASE_IMAGE=$base CRDESIGN_REDIS_IMAGE=$redis
#   docker-compose -f docker-compose.yml -f deploy/standin/docker-compose.standin.yml build api
#   docker-compose -f docker-compose.yml -f deploy/standin/docker-compose.standin.yml up -d
# It swaps base images only: the settings (production, bounds, password) stay the shipped ones.
# Paths are relative to the first file's directory, the repository root.

# The build uses the host's network: pip reaches the package index through it.
x-standin-image: &standin-image
  build:
    args:
      BASE_IMAGE: ${CRDESIGN_BASE_IMAGE:?set CRDESIGN_BASE_IMAGE (deploy/standin/build-images.sh)}
    network: host

services:
  redis:
    image: ${CRDESIGN_REDIS_IMAGE:?set CRDESIGN_REDIS_IMAGE (deploy/standin/build-images.sh)}
  api: *standin-image
  worker: *standin-image
  flower: *standin-image
