# Settings shared by the API and the workers (the service reads one settings object in every
# process). Tokens are in the Secret crdesign-tokens: see examples/secret.yaml.
apiVersion: v1
kind: ConfigMap
metadata:
  name: crdesign-config
  labels:
    app.kubernetes.io/part-of: crdesign
data:
  CRDESIGN_REDIS_URL: redis://redis:6379/0
  # production refuses placeholder tokens (those starting with "change-me")
  CRDESIGN_ENVIRONMENT: production
  # The workers' terminationGracePeriodSeconds (worker.yaml) must stay above this.
  CRDESIGN_EVAL_TIME_LIMIT: "300"
  CRDESIGN_STALL_SECONDS: "600"
