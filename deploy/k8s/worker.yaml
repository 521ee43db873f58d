# Celery workers: one evaluation process per pod; scale with
#   kubectl scale deployment/crdesign-worker --replicas=N
# Stateless: acks_late and the watchdog make a lost pod cost only a re-run evaluation.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: crdesign-worker
  labels:
    app.kubernetes.io/name: crdesign-worker
    app.kubernetes.io/part-of: crdesign
spec:
  replicas: 4
  selector:
    matchLabels:
      app.kubernetes.io/name: crdesign-worker
  template:
    metadata:
      labels:
        app.kubernetes.io/name: crdesign-worker
        app.kubernetes.io/part-of: crdesign
    spec:
      # Above CRDESIGN_EVAL_TIME_LIMIT (300 s): on SIGTERM Celery's warm shutdown lets the
      # running evaluation finish before the pod is killed.
      terminationGracePeriodSeconds: 330
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
      containers:
        - name: worker
          # Replace with the image built from deploy/Dockerfile and pushed to your registry.
          image: crdesign:latest
          command: ["crdesign", "worker", "--concurrency", "1"]
          # The same settings as the API: one settings object serves every process.
          envFrom:
            - configMapRef:
                name: crdesign-config
          env:
            - name: CRDESIGN_API_TOKENS
              valueFrom:
                secretKeyRef:
                  name: crdesign-tokens
                  key: CRDESIGN_API_TOKENS
          resources:
            requests:
              cpu: "1"
              memory: 1Gi
            limits:
              memory: 1536Mi
          securityContext:
            allowPrivilegeEscalation: false
