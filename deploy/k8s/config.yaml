# Settings shared by the API and the workers (the service reads one settings object in every
# process). Secrets are apart: the API tokens in crdesign-tokens and the Redis password in
# crdesign-redis (see examples/secret.yaml); the Redis URL, which carries that password, is
# composed in api.yaml and worker.yaml from the Secret.
apiVersion: v1
kind: ConfigMap
metadata:
  name: crdesign-config
  labels:
    app.kubernetes.io/part-of: crdesign
data:
  # production refuses placeholder tokens (those starting with "change-me")
  CRDESIGN_ENVIRONMENT: production
  # The workers' terminationGracePeriodSeconds (worker.yaml) must stay above this.
  CRDESIGN_EVAL_TIME_LIMIT: "300"
  CRDESIGN_STALL_SECONDS: "600"
