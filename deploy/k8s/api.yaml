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
    spec:
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
      containers:
        - name: api
          # Replace with the image built from deploy/Dockerfile and pushed to your registry.
          image: crdesign:latest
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
            # workspaces are built in the API's own processes: one at a time here, each
            # within 1 GiB, so the pod stays under its memory limit (a costlier build: 422)
            - name: CRDESIGN_BUILD_WORKERS
              value: "1"
            - name: CRDESIGN_BUILD_MEMORY_MB
              value: "1024"
          readinessProbe:
            httpGet:
              path: /readyz
              port: http
            periodSeconds: 5
            failureThreshold: 3
          livenessProbe:
            httpGet:
              path: /healthz
              port: http
            initialDelaySeconds: 10
            periodSeconds: 10
            failureThreshold: 3
          resources:
            requests:
              cpu: 250m
              memory: 512Mi
            limits:
              memory: 2Gi
          securityContext:
            allowPrivilegeEscalation: false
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
