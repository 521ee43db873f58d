# The service's two Secrets. REPLACE every placeholder below with a long random value (e.g.
# `python -c "import secrets; print(secrets.token_urlsafe(32))"`, which is also safe inside a
# URL) before applying. This file sits in a subdirectory so that `kubectl apply -f deploy/k8s/`
# never overwrites the real Secrets with these placeholders; apply it yourself once edited:
#   kubectl apply -f deploy/k8s/examples/secret.yaml
#
# API tokens: a JSON object, bearer token -> owner. With CRDESIGN_ENVIRONMENT=production the
# service refuses tokens that start with "change-me".
apiVersion: v1
kind: Secret
metadata:
  name: crdesign-tokens
  labels:
    app.kubernetes.io/part-of: crdesign
type: Opaque
stringData:
  CRDESIGN_API_TOKENS: '{"change-me-alice": "alice", "change-me-bob": "bob"}'
---
# Redis's password (requirepass): Redis, the API and the workers read it from here. Letters,
# digits, "-" and "_" only: it is written into the Redis URL as it stands.
apiVersion: v1
kind: Secret
metadata:
  name: crdesign-redis
  labels:
    app.kubernetes.io/part-of: crdesign
type: Opaque
stringData:
  password: change-me-redis-password
