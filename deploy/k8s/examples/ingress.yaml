# An example Ingress with TLS for the API (not applied by `kubectl apply -f deploy/k8s/`).
# Edit the host, the ingress class and the certificate's Secret, then:
#   kubectl apply -f deploy/k8s/examples/ingress.yaml
# The certificate: a kubernetes.io/tls Secret made once with
#   kubectl create secret tls crdesign-tls --cert=fullchain.pem --key=privkey.pem
# or issued by cert-manager (add its annotation, e.g. cert-manager.io/cluster-issuer: <issuer>).
# The annotations are ingress-nginx's: event streams (GET /v1/jobs/{id}/events) are sent as
# they happen (no buffering) and stay open longer than the default 60 s; uploads of up to
# CRDESIGN_MAX_UPLOAD_BYTES (20 MiB) and their form fields pass. Other controllers have their
# own names for these.
apiVersion: networking.k8s.io/v1
kind: Ingress
metadata:
  name: crdesign-api
  labels:
    app.kubernetes.io/name: crdesign-api
    app.kubernetes.io/part-of: crdesign
  annotations:
    nginx.ingress.kubernetes.io/ssl-redirect: "true"
    nginx.ingress.kubernetes.io/proxy-buffering: "off"
    nginx.ingress.kubernetes.io/proxy-read-timeout: "3600"
    nginx.ingress.kubernetes.io/proxy-body-size: 24m
spec:
  ingressClassName: nginx
  tls:
    - hosts: ["crdesign.example.com"]
      secretName: crdesign-tls
  rules:
    - host: crdesign.example.com
      http:
        paths:
          - path: /
            pathType: Prefix
            backend:
              service:
                name: crdesign-api
                port:
                  name: http
