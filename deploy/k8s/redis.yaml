# Redis: Celery broker, job state and event streams. One instance on a persistent volume with
# AOF, so jobs and queued tasks survive a restart; noeviction because results never expire
# before their retention time: when full it refuses writes ("OOM command not allowed", the
# API answers 503) instead of being killed at its pod limit. A password (requirepass) from
# the Secret crdesign-redis.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: redis-data
  labels:
    app.kubernetes.io/name: redis
    app.kubernetes.io/part-of: crdesign
spec:
  accessModes: ["ReadWriteOnce"]
  resources:
    requests:
      storage: 10Gi
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: redis
  labels:
    app.kubernetes.io/name: redis
    app.kubernetes.io/part-of: crdesign
spec:
  replicas: 1
  # Recreate: two pods must never write the same AOF (and a ReadWriteOnce volume
  # cannot be attached to both).
  strategy:
    type: Recreate
  selector:
    matchLabels:
      app.kubernetes.io/name: redis
  template:
    metadata:
      labels:
        app.kubernetes.io/name: redis
        app.kubernetes.io/part-of: crdesign
    spec:
      # the Pod Security "restricted" profile; a uid of its own above the host's range (the
      # image's redis user, 999, could be a host user's), and the volume made writable for its
      # group: fsGroup also opens to it the files an earlier Redis wrote there as root
      securityContext:
        runAsNonRoot: true
        runAsUser: 10002
        runAsGroup: 10002
        fsGroup: 10002
        seccompProfile:
          type: RuntimeDefault
      automountServiceAccountToken: false
      containers:
        - name: redis
          # a pinned patch release (7.2.11 fixes the Lua CVEs of 2025); bump it deliberately
          image: redis:7.2.11
          # maxmemory 1gb under the 2Gi limit: the rest is for allocator fragmentation,
          # client buffers and the AOF rewrite's forked child (copy-on-write)
          command:
            - redis-server
            - --appendonly
            - "yes"
            - --maxmemory
            - 1gb
            - --maxmemory-policy
            - noeviction
            - --requirepass
            - $(REDIS_PASSWORD)
          ports:
            - name: redis
              containerPort: 6379
          env:
            - name: REDIS_PASSWORD
              valueFrom:
                secretKeyRef:
                  name: crdesign-redis
                  key: password
            # redis-cli (the probes) authenticates with this
            - name: REDISCLI_AUTH
              valueFrom:
                secretKeyRef:
                  name: crdesign-redis
                  key: password
          # Ready on PONG only: NOAUTH (a wrong or missing password) and LOADING (reading the
          # AOF after a restart) fail it, where redis-cli alone exits 0 on an error reply.
          # Alive on PONG or LOADING: loading a large AOF takes minutes, and killing Redis
          # for it would start the loading again.
          readinessProbe:
            exec:
              command: ["sh", "-c", "redis-cli -h 127.0.0.1 ping | grep -qx PONG"]
            periodSeconds: 5
            timeoutSeconds: 3
          livenessProbe:
            exec:
              command: ["sh", "-c", "redis-cli -h 127.0.0.1 ping | grep -qE '^(PONG|LOADING)'"]
            initialDelaySeconds: 10
            periodSeconds: 10
            timeoutSeconds: 3
            failureThreshold: 6
          resources:
            requests:
              cpu: 250m
              memory: 1280Mi
            limits:
              # one serving thread and the AOF rewrite's child
              cpu: "2"
              memory: 2Gi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: data
              mountPath: /data
      volumes:
        - name: data
          persistentVolumeClaim:
            claimName: redis-data
---
apiVersion: v1
kind: Service
metadata:
  name: redis
  labels:
    app.kubernetes.io/name: redis
    app.kubernetes.io/part-of: crdesign
spec:
  selector:
    app.kubernetes.io/name: redis
  ports:
    - name: redis
      port: 6379
      targetPort: redis
