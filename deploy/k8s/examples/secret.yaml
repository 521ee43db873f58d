# API tokens: a JSON object, bearer token -> owner. REPLACE the placeholder tokens below with
# long random ones (e.g. `python -c "import secrets; print(secrets.token_urlsafe(32))"`) before
# applying: with CRDESIGN_ENVIRONMENT=production the service refuses tokens that start with
# "change-me". This file sits in a subdirectory so that `kubectl apply -f deploy/k8s/` never
# overwrites the real Secret with these placeholders; apply it yourself once edited:
#   kubectl apply -f deploy/k8s/examples/secret.yaml
apiVersion: v1
kind: Secret
metadata:
  name: crdesign-tokens
  labels:
    app.kubernetes.io/part-of: crdesign
type: Opaque
stringData:
  CRDESIGN_API_TOKENS: '{"change-me-alice": "alice", "change-me-bob": "bob"}'
