# The HTTP API. Stateless: every job lives in Redis, so any replica serves any request.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: crdesign-api
  labels:
    app.kubernetes.io/name: crdesign-api
    app.kubernetes.io/part-of: crdesign
spec:
  replicas: 2
  selector:
    matchLabels:
      app.kubernetes.io/name: crdesign-api
  template:
    metadata:
      labels:
        app.kubernetes.io/name: crdesign-api
        app.kubernetes.io/part-of: crdesign
      # For a Prometheus that discovers pods by these annotations (its usual kubernetes-pods
      # job): the worker autoscaler's queue metric comes from /metrics (docs/DEPLOY.md).
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "8000"
        prometheus.io/path: /metrics
    spec:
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
        - name: api
          # The image built from deploy/Dockerfile, tagged with the project's version; push it
          # to your registry and name it here (and in worker.yaml) as <registry>/crdesign:<tag>.
          image: crdesign:0.1.0
          command: ["crdesign", "serve", "--host", "0.0.0.0", "--port", "8000"]
          ports:
            - name: http
              containerPort: 8000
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
            # workspaces are built in the API's own processes: one at a time here, each
            # within 1 GiB, so the pod stays under its memory limit (a costlier build: 422)
            - name: CRDESIGN_BUILD_WORKERS
              value: "1"
            - name: CRDESIGN_BUILD_MEMORY_MB
              value: "1024"
            # what the processes write goes to /tmp (the read-only root takes nothing)
            - name: NUMBA_CACHE_DIR
              value: /tmp/numba-cache
            - name: MPLCONFIGDIR
              value: /tmp/matplotlib
          # /readyz: Redis answers within its deadline; /healthz: the process serves
          readinessProbe:
            httpGet:
              path: /readyz
              port: http
            periodSeconds: 5
            timeoutSeconds: 3
            failureThreshold: 3
          livenessProbe:
            httpGet:
              path: /healthz
              port: http
            initialDelaySeconds: 10
            periodSeconds: 10
            timeoutSeconds: 3
            failureThreshold: 3
          resources:
            requests:
              cpu: 250m
              memory: 512Mi
            limits:
              # the event loop and one workspace build side by side
              cpu: "2"
              memory: 2Gi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: tmp
              mountPath: /tmp
      volumes:
        # temporary files (exports are written here before they are sent), numba's kernel
        # cache, matplotlib's font cache
        - name: tmp
          emptyDir:
            sizeLimit: 1Gi
---
apiVersion: v1
kind: Service
metadata:
  name: crdesign-api
  labels:
    app.kubernetes.io/name: crdesign-api
    app.kubernetes.io/part-of: crdesign
spec:
  selector:
    app.kubernetes.io/name: crdesign-api
  ports:
    - name: http
      port: 8000
      targetPort: http
---
# Voluntary disruptions (a node drain, a cluster upgrade) leave one API replica serving.
apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: crdesign-api
  labels:
    app.kubernetes.io/name: crdesign-api
    app.kubernetes.io/part-of: crdesign
spec:
  minAvailable: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: crdesign-api
