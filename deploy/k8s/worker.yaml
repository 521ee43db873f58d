# Celery workers: one evaluation process per pod, scaled by the HorizontalPodAutoscaler below
# (CPU and waiting work; the Deployment sets no replicas so that `kubectl apply` does not undo
# its scaling).
# Stateless: acks_late and the watchdog make a lost pod cost only a re-run evaluation.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: crdesign-worker
  labels:
    app.kubernetes.io/name: crdesign-worker
    app.kubernetes.io/part-of: crdesign
spec:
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
      # the Pod Security "restricted" profile; the image's user is numeric (10001)
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      automountServiceAccountToken: false
      initContainers:
        # The root filesystem is read-only and /tmp an empty volume: copy into it the numba
        # kernels the image compiled at build time (else every pod compiles them again).
        - name: kernels
          image: crdesign:0.1.0
          command:
            - sh
            - -c
            - if [ -d /tmp/numba-cache ]; then cp -R /tmp/numba-cache /scratch/; fi
          resources:
            requests:
              cpu: 100m
              memory: 64Mi
            limits:
              cpu: 500m
              memory: 128Mi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: tmp
              mountPath: /scratch
      containers:
        - name: worker
          # The image built from deploy/Dockerfile: the same as in api.yaml.
          image: crdesign:0.1.0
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
            - name: REDIS_PASSWORD
              valueFrom:
                secretKeyRef:
                  name: crdesign-redis
                  key: password
            - name: CRDESIGN_REDIS_URL
              value: redis://:$(REDIS_PASSWORD)@redis:6379/0
            # what the processes write goes to /tmp (the read-only root takes nothing)
            - name: NUMBA_CACHE_DIR
              value: /tmp/numba-cache
            - name: MPLCONFIGDIR
              value: /tmp/matplotlib
          # Alive while this worker's heartbeat (renewed every second, expiring after 6 s)
          # is in Redis; with Redis unreachable the probe passes (a restart would not help).
          # The startup probe allows for loading or compiling the kernels first.
          startupProbe:
            exec:
              command: ["python", "-m", "worker.alive"]
            periodSeconds: 10
            timeoutSeconds: 10
            failureThreshold: 60
          livenessProbe:
            exec:
              command: ["python", "-m", "worker.alive"]
            periodSeconds: 20
            timeoutSeconds: 10
            failureThreshold: 3
          resources:
            requests:
              cpu: "1"
              memory: 1Gi
            limits:
              # one evaluation process and the main process (heartbeat, watchdog, broker)
              cpu: 1500m
              memory: 1536Mi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: tmp
              mountPath: /tmp
      volumes:
        # numba's kernel cache, matplotlib's font cache, temporary files
        - name: tmp
          emptyDir:
            sizeLimit: 512Mi
---
# Workers scale on CPU and on waiting work, whichever asks for more pods. CPU: a busy worker
# uses its whole 1-CPU request, an idle one almost none (needs the cluster's metrics server).
# Waiting work: crdesign_pending_messages, the evaluation messages no worker can take yet (each
# already holds its CRDESIGN_DISPATCH_SLACK share), from the API's /metrics through Prometheus
# and a metrics adapter (examples/prometheus-adapter.yaml). Without the adapter this HPA still
# scales up on CPU but never down (docs/DEPLOY.md, "Autoscaling the workers"). Scale-down is
# slow and one pod at a time: each stopping worker first finishes its evaluation (the grace
# period above).
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: crdesign-worker
  labels:
    app.kubernetes.io/name: crdesign-worker
    app.kubernetes.io/part-of: crdesign
spec:
  scaleTargetRef:
    apiVersion: apps/v1
    kind: Deployment
    name: crdesign-worker
  minReplicas: 2
  maxReplicas: 16
  metrics:
    - type: Resource
      resource:
        name: cpu
        target:
          type: Utilization
          averageUtilization: 70
    # A generation is cut into about four messages per worker and each holds two (the slack), so
    # one job leaves at most about two waiting per worker: above four, two or more jobs are
    # waiting for the same workers.
    - type: External
      external:
        metric:
          name: crdesign_pending_messages
        target:
          type: AverageValue
          averageValue: "4"
  behavior:
    scaleDown:
      stabilizationWindowSeconds: 300
      policies:
        - type: Pods
          value: 1
          periodSeconds: 60
---
# Voluntary disruptions (a node drain, a cluster upgrade) take one worker at a time.
apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: crdesign-worker
  labels:
    app.kubernetes.io/name: crdesign-worker
    app.kubernetes.io/part-of: crdesign
spec:
  maxUnavailable: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: crdesign-worker
